"""teac-np: Trust Entropy Actor-Critic (TEAC) from scratch in NumPy.

Modules, one idea each: ``nn`` (layers and backprop), ``distributions`` (the tanh-Gaussian
policy), ``optim`` (Adam, polyak), ``losses`` (one function per equation), ``agent``
(Algorithm 1), ``replay``, ``train`` (the loop), ``cli`` (the command line), ``bench``
(speed), ``tabular`` (finite MDPs for Lemma 1 and 2) and ``notebook`` (helpers for the
teaching notebooks; the algorithm does not use it).
"""

__version__ = "0.1.0"
