"""The algorithm: layers, networks, the tanh-Gaussian, losses (one per equation), Adam, agent."""
