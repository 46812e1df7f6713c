"""The task: observation, outcomes and reward (rules), case sampling, the Gymnasium environments and test protocols."""
