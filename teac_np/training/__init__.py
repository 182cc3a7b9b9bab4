"""Training machinery: config, replay buffer, environments, the loop, evaluation, checkpoints."""
