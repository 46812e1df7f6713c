"""The learning agent: DDPG/TD3, actor and critic, the update by hand, replay buffer and exploration noise.

It imports nothing else of abts.
"""
