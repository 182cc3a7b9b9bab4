"""teac-np: Trust Entropy Actor-Critic (TEAC) from scratch in NumPy.

Modules, one idea each: ``nn`` (layers and backprop), ``distributions`` (the tanh-Gaussian
policy), ``optim`` (Adam, polyak), ``losses`` (one function per equation), ``agent``
(Algorithm 1), ``replay``, ``train`` (the loop), ``cli`` (the command line).
"""

__version__ = "0.1.0"
