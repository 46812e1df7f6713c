"""The learning agent: DDPG/TD3, actor and critic, the update by hand, replay buffer and exploration noise (no other
abts import)."""
