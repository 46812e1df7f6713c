"""The world abts simulates: scenarios, cases, SUMO networks, sites, the vehicle model and the libsumo stepper."""
