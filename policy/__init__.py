"""PyTorch side: networks, replay, the DQN / DDQN / D3QN / LND3QN agents, training and evaluation.

Filled by the training issue. Nothing here yet.
"""
