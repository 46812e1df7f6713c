"""Controllers: trained policies as files, rule-based controllers, the safety filter, RSS, and their combinations."""
