"""PyTorch side: networks, replay, the DQN / DDQN / D3QN / LND3QN agents, training and evaluation.

config (TrainConfig) and env_setup (the env and scenes a policy trains or is evaluated in), the agent and its
networks, replay, the training loop (train) and its runner (run: fresh, resumed, on Ray through distributed),
checkpoints with their observation contract, evaluation, reports and sweeps.
"""
