"""PPO-clip for continuous actions (Schulman et al., 2017), on the project's layers."""
