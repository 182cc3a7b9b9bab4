"""teac-np's ``sac`` against Stable-Baselines3's ``SAC``, update for update (the bench extra).

Both agents start from the same weights (SB3's, copied into teac-np's layout), get the
same minibatches (SB3's replay buffer is replaced by a queue of ours) and the same
reparameterisation noise (``torch.distributions.Normal.rsample`` draws from a queue of our
ξ), in float64. After each update the critics, their targets, the actor and the
temperature are compared. What had to be matched, and why (the table of
``derivations/sac_baseline.md`` has it all, with the measured differences):

* SB3's critic loss carries a ½ (``critic_loss_half``); SB3's tanh correction is
  ``log(1 − a² + 1e-6)`` (``tanh_eps = 1e-6``). Both are options, which the ``sac`` preset
  sets; the paper has neither.
* SB3's ``preprocess_obs`` casts observations to float32; the check keeps them float64.
* One learning rate for actor, critics and temperature (SB3 has one); Adam's ε = 1e-8 and
  β = (0.9, 0.999) in both; polyak κ = 0.005; γ = 0.99; log-std clamp [−20, 2]; target
  entropy −dim A; initial temperature 1; log β stepped by Adam on the gradient
  −mean(log π + H̄), which is ``dual_param = "log"`` with Eq. 48's gradient.
* SB3 steps the temperature before the critic, teac-np after the actor; both use the
  temperature from before the step in the target and in the actor loss, so the order
  changes nothing.
* SB3's noise is drawn for s first, then for s'; teac-np's ξ is one (2N, A) array, rows
  :N for s and N: for s'.

``python -m teac_np.bench.sb3_sac`` prints the largest differences after 1 and 100 updates,
with every choice matched and with each of the paper's choices kept instead.
"""

from __future__ import annotations

import contextlib

import numpy as np

from teac_np.cli_args import OneLineParser, count_int
from teac_np.core.agent import TEACAgent
from teac_np.training.config import make_config

OBS_DIM, ACT_DIM = 11, 3  # Hopper's


def _set_linear(W, b, layer):
    """Copy a torch ``nn.Linear`` into our (in, out) weight and bias views."""
    W[...] = layer.weight.detach().numpy().T
    b[...] = layer.bias.detach().numpy().reshape(b.shape)


def _linears(module):
    import torch

    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def copy_actor(model, actor):
    """SB3's latent_pi, mu and log_std heads into our one MLP whose last layer is [μ, ℓ]."""
    trunk = _linears(model.actor.latent_pi)
    params = actor.params
    for i, layer in enumerate(trunk):
        _set_linear(params[f"W{i}"], params[f"b{i}"], layer)
    last = len(trunk)
    mu, ls = model.actor.mu, model.actor.log_std
    W = np.concatenate([mu.weight.detach().numpy().T, ls.weight.detach().numpy().T], axis=1)
    params[f"W{last}"][...] = W
    params[f"b{last}"][...] = np.concatenate([mu.bias.detach().numpy(),
                                              ls.bias.detach().numpy()])


def copy_critic(sb3_critic, critic):
    """SB3's q_networks (one Sequential each) into our ensemble TwinQ."""
    params = critic.params
    for k, qnet in enumerate(sb3_critic.q_networks):
        for i, layer in enumerate(_linears(qnet)):
            _set_linear(params[f"W{i}"][k], params[f"b{i}"][k], layer)


def _critic_flat(sb3_critic, like):
    out = like.clone()
    copy_critic(sb3_critic, out)
    return out.flat


def _actor_flat(model, like):
    out = like.clone()
    copy_actor(model, out)
    return out.flat


def build(hidden=(16, 16), lr=1e-3, batch=32, seed=0, log_std_bias=None, **ours):
    """SB3's SAC (float64) and our ``sac`` agent from its weights. ``ours`` overrides our
    config (``critic_loss_half``, ``tanh_eps``). ``log_std_bias`` (one number per action
    dimension) replaces the bias of SB3's log-std head before the copy: a value far outside
    [−20, 2] puts that dimension's log-std on the clamp, where neither takes a gradient."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import Logger

    torch.manual_seed(seed)
    model = SAC("MlpPolicy", gym.make("Hopper-v5"), learning_rate=lr, buffer_size=batch,
                learning_starts=0, batch_size=batch, tau=0.005, gamma=0.99, train_freq=1,
                gradient_steps=1, ent_coef="auto", target_entropy="auto",
                policy_kwargs={"net_arch": list(hidden)}, seed=seed, device="cpu")
    model.set_logger(Logger(folder=None, output_formats=[]))  # train() records to it
    if log_std_bias is not None:
        with torch.no_grad():
            model.actor.log_std.bias.copy_(torch.as_tensor(np.asarray(log_std_bias,
                                                                      dtype=np.float64)))
    cfg = make_config("sac", hidden=tuple(hidden), dtype="float64", lr_actor=lr,
                      lr_critic=lr, lr_beta=lr, batch_size=batch, **ours)
    agent = TEACAgent(OBS_DIM, ACT_DIM, cfg, np.random.default_rng(seed))
    copy_actor(model, agent.actor)
    agent.old_actor.net.copy_from(agent.actor.net)
    copy_critic(model.critic, agent.critic)
    copy_critic(model.critic_target, agent.critic_target)
    return model, agent


@contextlib.contextmanager
def float64_torch():
    """torch's default dtype float64, and SB3's float32 cast of observations turned off."""
    import stable_baselines3.common.policies as policies
    import torch

    old_dtype, old_pre = torch.get_default_dtype(), policies.preprocess_obs
    torch.set_default_dtype(torch.float64)
    policies.preprocess_obs = lambda obs, space, normalize_images=True: obs
    try:
        yield
    finally:
        torch.set_default_dtype(old_dtype)
        policies.preprocess_obs = old_pre


@contextlib.contextmanager
def fed(model, batches, noises):
    """SB3 draws its minibatches from ``batches`` and its N(0, I) noise from ``noises``."""
    import torch
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    def sample(batch_size, env=None):
        s, a, r, s2, d = (torch.as_tensor(x) for x in batches.pop(0))
        return ReplayBufferSamples(s, a, s2, d[:, None], r[:, None])

    def rsample(self, sample_shape=()):
        return self.loc + self.scale * torch.as_tensor(noises.pop(0))

    old = torch.distributions.Normal.rsample
    model.replay_buffer.sample = sample
    torch.distributions.Normal.rsample = rsample
    try:
        yield
    finally:
        torch.distributions.Normal.rsample = old


def random_batch(rng, n):
    """A synthetic minibatch ``(s, a, r, s', d)`` in float64, actions inside (−1, 1)."""
    return (rng.standard_normal((n, OBS_DIM)), np.tanh(rng.standard_normal((n, ACT_DIM))),
            rng.standard_normal(n), rng.standard_normal((n, OBS_DIM)),
            (rng.random(n) < 0.1).astype(np.float64))


def differences(model, agent):
    """Largest absolute difference per network (and the temperature) between the two."""
    return {
        "critic": float(np.max(np.abs(_critic_flat(model.critic, agent.critic)
                                      - agent.critic.flat))),
        "critic_target": float(np.max(np.abs(_critic_flat(model.critic_target,
                                                          agent.critic_target)
                                             - agent.critic_target.flat))),
        "actor": float(np.max(np.abs(_actor_flat(model, agent.actor) - agent.actor.flat))),
        "log_beta": abs(float(model.log_ent_coef.detach().numpy()[0]) - np.log(agent.beta)),
    }


def run(n_updates, checkpoints=(1,), seed=0, batch=32, log_std_bias=None, **ours):
    """Run both for ``n_updates`` on the same data and noise; the differences after each
    update count in ``checkpoints``: ``{count: {network: max |diff|}}``."""
    with float64_torch():
        model, agent = build(batch=batch, seed=seed, log_std_bias=log_std_bias, **ours)
        rng = np.random.default_rng(seed + 1)
        out = {}
        for k in range(1, n_updates + 1):
            batch_k = random_batch(rng, batch)
            xi = rng.standard_normal((2 * batch, ACT_DIM))
            with fed(model, [batch_k], [xi[:batch], xi[batch:]]):
                model.train(gradient_steps=1, batch_size=batch)
            agent.update(batch_k, xi=xi)
            if k in checkpoints:
                out[k] = differences(model, agent)
        return out


SETTINGS = {
    "every choice SB3's (the sac preset: critic_loss_half, tanh_eps = 1e-6)": {},
    "the paper's: no ½ in the critic loss": {"critic_loss_half": False},
    "the paper's: the exact tanh correction": {"tanh_eps": 0.0},
    "the paper's: both (sac-haarnoja)": {"critic_loss_half": False, "tanh_eps": 0.0},
}


def main(argv=None):
    parser = OneLineParser(prog="python -m teac_np.bench.sb3_sac",
                           description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=count_int, default=100,
                        help="updates of each side (default 100)")
    args = parser.parse_args(argv)
    marks = (1, args.updates)
    print(f"largest |teac-np - SB3| after {marks[0]} and {marks[1]} updates (float64)")
    for label, ours in SETTINGS.items():
        result = run(args.updates, marks, **ours)
        print(label)
        for k in marks:
            print(f"  {k:>4} updates: " + ", ".join(f"{n} {v:.1e}" for n, v in result[k].items()))


if __name__ == "__main__":
    main()
