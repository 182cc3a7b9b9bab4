"""teac-np: Trust Entropy Actor-Critic (TEAC) from scratch in NumPy.

Subpackages, each importing only those before it (``tests/test_layout.py``):

* ``core``, the algorithm: ``core.layers`` (linear, ReLU, tanh: forward and backward with
  returned caches), ``core.nn`` (MLPs composed from those layers, the twin critics),
  ``core.workspace`` (reused working memory), ``core.distributions`` (the tanh-Gaussian
  policy), ``core.losses`` (one function per equation), ``core.optim`` (Adam, polyak) and
  ``core.agent`` (Algorithm 1).
* ``theory``: ``theory.tabular`` (finite MDPs for Lemma 1 and 2).
* ``training``: ``training.config`` (every hyperparameter), ``training.replay``,
  ``training.envs`` (Gymnasium environments, action scaling, exact resume),
  ``training.loop`` (the training loop), ``training.evaluate`` (deterministic episodes,
  videos), ``training.checkpoint`` (pickle-free checkpoints and their formats),
  ``training.checkpoint_checks`` (shapes, dtypes and ranges of the arrays read),
  ``training.rundir`` (a run directory's lock and integrity checks),
  ``training.state_ranges`` (the valid range of every value a checkpoint carries),
  ``training.progress`` (progress bar or lines, Ctrl-C, the progress.csv rows),
  ``training.provenance`` (the commit that made a run), ``training.sweep_spec`` (sweep
  specs), ``training.runner`` (one run's train process), ``training.sweep`` (``teac-np
  sweep``, local backend), ``training.sweep_ray`` (its Ray backend) and
  ``training.ppo_config`` (PPO's hyperparameters), ``training.peer_config`` (a peer's run,
  SB3's SAC or PPO, as a sweep's run).
* ``ppo``, PPO-clip on the same layers: ``ppo.losses`` (one function per equation),
  ``ppo.normalize`` (running normalisers), ``ppo.agent``, ``ppo.rollout``, ``ppo.trainer``
  (the loop), ``ppo.checkpoint``, ``ppo.state_ranges`` (the valid range of every value its
  checkpoint carries), ``ppo.evaluate`` and ``ppo.progress`` (its columns).
* ``checks``: ``checks.gradcheck`` (finite differences), ``checks.suite``,
  ``checks.loss_checks`` and ``checks.ppo_checks`` (the registered checks),
  ``checks.report`` (the report).
* ``bench``: ``bench.speed`` (``teac-np bench``), ``bench.floor`` (the fastest a step
  could be), ``bench.peers`` (SB3, SBX and the matmul ceiling), ``bench.ppo_speed`` (our PPO
  against SB3's), ``bench.concurrent`` (N loops at once), ``bench.sb3_sac`` (the ``sac``
  update against SB3's, update for update), ``bench.peer_train`` (SB3's SAC and PPO
  trained and evaluated by teac-np's protocol).
* ``analysis``: ``analysis.runs`` (reading runs and sweeps), ``analysis.progress_csv`` (a
  run's ``progress.csv``, each column in its range), ``analysis.plotting`` (figures),
  ``analysis.summarize`` (the results table), ``analysis.rl_stats`` (its IQM, bootstrap
  intervals and probability of improvement, by rliable), ``analysis.binds`` (does the trust
  region bind) and ``analysis.notebook`` (helpers for the teaching notebooks).

``cli`` is the ``teac-np`` command line; ``cli_args`` its parser class, whose errors are one
line, and the types of its integer flags, each with its range (every command and script
uses them).
"""

__version__ = "0.1.0"
