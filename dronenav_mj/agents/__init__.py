"""Agents: tabular Q-learning, DQN and its variants, and the paper's ANI+DVN actor-critic."""
