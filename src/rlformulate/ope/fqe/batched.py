"""K FQE fits trained together as one batched model: the bootstrap ensemble at the cost of about one fit.

``fit_fqe_ensemble`` with ``ope.fqe.ensemble: K > 1`` fits K d3rlpy ``DiscreteFQE`` models, fit k on
its own bootstrap resample of the episodes with seed ``seed + k``. Run one after another, that is K
times the cost of one fit, although each step of each fit is a small matrix product on 128 rows that
leaves most of a core idle. Here the K Q-networks are stacked (``torch.func.stack_module_state``)
and each step runs all K at once (``torch.func.vmap`` of ``functional_call``): one forward, one
backward and one Adam step for the K members. d3rlpy's MLP (Linear and ReLU layers, what
``hidden_units`` builds, with a LayerNorm after each under ``layer_norm``) runs as batched matrix
products (``torch.baddbmm`` on the stacked weights); any other network through ``vmap``.

What each member computes is d3rlpy's ``DiscreteFQEImpl.inner_update``, member by member:

- target ``y = r + gamma * (1 - terminal) * Q_target(s', pi(s'))`` (or, for a stochastic target
  policy, ``sum_a pi(a | s') Q_target(s', a)``: ``rlformulate.ope.fqe.expected``), with ``pi(s')``
  computed once per transition as the fast trainer does (``TargetPolicyActions``);
- loss: Huber (beta 1) of ``Q(s, a) - y`` (or 0.5 (Q - y)^2 with ``loss: squared``,
  ``rlformulate.ope.fqe.regression``), the mean over the member's minibatch; the K members'
  losses are summed, so each member's gradient is its own loss's gradient;
- with ``ope.fqe.pessimism: beta > 0`` (this model only), the pessimistic target of the next section;
- with ``ope.fqe.prior_scale: beta > 0`` (this model only), randomized prior functions: member k's Q is its
  network plus beta times a fixed random network of its own, in the step, its target and V(s0)
  (``rlformulate.ope.fqe.prior``); the prior's values at each transition's s and s' are computed once;
- Adam with d3rlpy's defaults (lr from the config, betas (0.9, 0.999), eps 1e-8), fused as in the
  fast trainer; Adam is elementwise, so one Adam over the stacked weights is K Adams; with
  ``lr_schedule: cosine`` its learning rate follows d3rlpy's ``CosineAnnealingLRFactory`` (T_max n_steps);
- a hard copy of the online weights into the target weights after the step whose grad step
  (counted from 0) is a multiple of ``target_update_interval``, or with ``target_tau`` d3rlpy's
  ``soft_sync`` after every step; ``weight_decay`` is Adam's L2 penalty, as d3rlpy's ``AdamFactory``.

A pessimistic target from the ensemble's spread (``pessimism: beta > 0``): every member k regresses on

    y_k = r + gamma * (1 - terminal) * (mean_j V_j(s') - beta * std_j V_j(s')),   V_j(s') = Q_target_j(s', pi(s'))

(or ``sum_a pi(a | s') Q_target_j(s', a)``), the mean and the (population) standard deviation over the K
members' *target* networks, all K evaluated on member k's own bootstrap minibatch of s' (a (K, K, B)
computation); each member still samples its own minibatch. This is the lower-confidence-bound backup
of pessimistic value iteration (Jin, Yang & Wang 2021, "Is Pessimism Provably Efficient for Offline
RL?") with the ensemble's spread as the uncertainty (as An et al. 2021, "Uncertainty-Based Offline RL
with Diversified Q-Ensemble", SAC-N / EDAC, use the ensemble's minimum), applied to evaluation: where
the members disagree about s', the backup is lowered. It is the *shared* pessimistic target that
Ghasemipour et al. 2022 ("Why So Pessimistic? Estimating Uncertainties for Offline RL through
Ensembles", MSG) compare with independent targets: members that share one target collapse towards
each other, so their spread, and the penalty with it, shrinks (measured here too:
docs/results/fqe-trust.md). With ``beta = 0`` the step is today's, member by member (its own target
network only), bit for bit.

Each member starts where its sequential fit would: a d3rlpy ``DiscreteFQE`` is built for it after
``d3rlpy.seed(seed_k)`` (the same initial weights), the fitter's preamble is replayed (its shape
probe draws one index) and the member's transition indices are then drawn from a copy of numpy's
global generator in that state, one epoch at a time, exactly as ``fast_fitter`` draws them. So the
batched ensemble equals K separate fits on the same resamples up to float rounding
(tests/ope/fqe/test_batched.py checks 1e-5). At the end each member's weights are written back into
its ``DiscreteFQE``, which then predicts as a sequential fit would.

Not supported, with a clear error (no config here can ask for them): ``n_critics`` other than 1 (not
a config field; d3rlpy's FQE default is 1) and observation, action or reward scalers. The batched
step runs eager: ``compile`` applies to single and sequential fits only.
"""

from __future__ import annotations

import copy
import logging
import time

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, stack_module_state, vmap
from torch.nn import functional as F

from rlformulate.config.sections import FQEConfig
from rlformulate.training.epochs import EpochLog

LOG = logging.getLogger("rlformulate")

_CHUNK = 4096  # TargetPolicyActions' chunk


class _QValues(nn.Module):
    """A d3rlpy Q-function's q values as a plain tensor (vmap needs tensors out)."""

    def __init__(self, q_func: nn.Module):
        super().__init__()
        self.q = q_func

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.q(x).q_value


def _linear_relu_layers(module: _QValues) -> list[tuple[str, str, str | None]] | None:
    """(weight, bias, what follows) of each layer when the Q-network is d3rlpy's MLP, else None.

    d3rlpy's ``VectorEncoder`` without dropout or batch norm is ``Sequential(Linear, ReLU, ...)``, with a
    ``LayerNorm`` after each ReLU under ``use_layer_norm``, and ``DiscreteMeanQFunction`` puts one
    ``Linear`` on it; such a network runs as batched matmuls (``torch.baddbmm``), a third of the cost of
    vmap's dispatch on one thread. What follows a layer: "relu", "relu+ln:<prefix>" (the LayerNorm's
    parameters are ``<prefix>.weight`` and ``<prefix>.bias``) or None (the output layer). Anything else: None.
    """
    q = module.q
    layers = getattr(getattr(q, "_encoder", None), "_layers", None)
    fc = getattr(q, "_fc", None)
    if not isinstance(layers, nn.Sequential) or not isinstance(fc, nn.Linear):
        return None
    mods, out, i = list(layers), [], 0
    while i < len(mods):
        if i + 1 >= len(mods) or type(mods[i]) is not nn.Linear or mods[i].bias is None or type(mods[i + 1]) is not nn.ReLU:
            return None
        after, step = "relu", 2
        if i + 2 < len(mods) and type(mods[i + 2]) is nn.LayerNorm:
            ln = mods[i + 2]
            if not ln.elementwise_affine or ln.bias is None or ln.eps != 1e-5:
                return None
            after, step = f"relu+ln:q._encoder._layers.{i + 2}", 3
        out.append((f"q._encoder._layers.{i}.weight", f"q._encoder._layers.{i}.bias", after))
        i += step
    if fc.bias is None or dict(module.named_buffers()):
        return None
    return [*out, ("q._fc.weight", "q._fc.bias", None)]


class _Member:
    """One member's d3rlpy FQE, its transitions and its index stream, as its sequential fit would have them."""

    def __init__(self, fqe, dataset, seed: int):
        import d3rlpy
        from d3rlpy.algos.utility import (
            assert_action_space_with_dataset,
            build_scalers_with_transition_picker,
        )

        from rlformulate.training.fast.sampler import TransitionSampler

        d3rlpy.seed(seed)  # as fit_fqe does, before the FQE's weights exist
        assert_action_space_with_dataset(fqe, dataset.dataset_info)  # fast_fitter's preamble, in its order
        build_scalers_with_transition_picker(fqe, dataset)
        if any((fqe.observation_scaler, fqe.action_scaler, fqe.reward_scaler)):
            raise ValueError("the batched FQE ensemble does not support scalers")
        shape = dataset.sample_transition().observation_signature.shape
        fqe.create_impl(shape[0] if len(shape) == 1 else shape, dataset.dataset_info.action_size)
        if len(fqe.impl.modules.q_funcs) != 1:
            raise ValueError("the batched FQE ensemble needs n_critics = 1")
        self.fqe = fqe
        self.sampler = TransitionSampler.for_algo(fqe, dataset)
        self.rng = np.random.RandomState()
        self.rng.set_state(np.random.get_state())  # the stream fast_fitter would draw this member's indices from
        policy = fqe.impl._algo  # the evaluated policy's impl (or StochasticTarget)
        x = self.sampler.scaled_next_observations()
        with torch.no_grad():
            self.target = torch.cat([policy.predict_best_action(x[i:i + _CHUNK]) for i in range(0, len(x), _CHUNK)])

    def draw(self, steps: int, batch_size: int) -> np.ndarray:  # (steps, batch_size)
        return self.rng.randint(self.sampler.n_transitions, size=(steps, batch_size))


class BatchedFQE:
    """K DiscreteFQE members, stacked; ``step(indices)`` is one d3rlpy FQE update of every member."""

    def __init__(self, members: list[_Member], gamma: float, learning_rate: float, target_update_interval: int,
                 loss: str = "huber", tau: float | None = None, weight_decay: float = 0.0, pessimism: float = 0.0,
                 cosine_steps: int | None = None, prior_scale: float = 0.0, prior_seeds: list[int] | None = None):
        self.members, self.gamma, self.interval = members, float(gamma), int(target_update_interval)
        self.loss, self.tau, self.pessimism, self.prior_scale = loss, tau, float(pessimism), float(prior_scale)
        if self.pessimism < 0 or (self.pessimism > 0 and len(members) < 2):
            raise ValueError(f"pessimism {pessimism} needs to be >= 0, and > 0 needs at least 2 members")
        if self.prior_scale < 0 or (self.prior_scale > 0 and self.pessimism > 0):
            raise ValueError(f"prior_scale {prior_scale} needs to be >= 0, and > 0 does not combine with pessimism")
        modules = [_QValues(m.fqe.impl.modules.q_funcs[0]) for m in members]
        params, buffers = stack_module_state(modules)
        self.params = {k: v.detach().clone().requires_grad_(True) for k, v in params.items()}
        self.target = {k: v.detach().clone() for k, v in params.items()}  # d3rlpy hard-syncs at construction
        self.buffers = buffers
        self._layers = _linear_relu_layers(modules[0])
        if self._layers is None:  # any other network: vmap of the module itself
            base = copy.deepcopy(modules[0]).to("meta")
            self._vmapped = vmap(lambda p, b, x: functional_call(base, (p, b), (x,)))  # (K, B, D) -> (K, B, A)
        self.optim = torch.optim.Adam(list(self.params.values()), lr=learning_rate, betas=(0.9, 0.999), eps=1e-8,
                                      weight_decay=float(weight_decay), amsgrad=False, fused=True)
        # d3rlpy's CosineAnnealingLRFactory(T_max=cosine_steps), stepped after every optimizer step as its OptimizerWrapper does
        self.lr_scheduler = (None if cosine_steps is None
                             else torch.optim.lr_scheduler.CosineAnnealingLR(self.optim, T_max=int(cosine_steps)))
        # all members' transitions in one table; member k's rows start at offsets[k]
        self.table = torch.cat([m.sampler.table for m in members])
        self.slices = members[0].sampler._slices
        sizes = [m.sampler.n_transitions for m in members]
        self.offsets = torch.as_tensor(np.concatenate([[0], np.cumsum(sizes)[:-1]]), dtype=torch.long)[:, None]
        self.next_target = torch.cat([m.target for m in members])  # (sum N,) actions or (sum N, A) probabilities
        self.grad_step = 0
        self.priors: list[nn.Module] = []  # member k's randomized prior (rlformulate.ope.fqe.prior), if any
        if self.prior_scale > 0:
            from rlformulate.ope.fqe.prior import prior_network

            seeds = prior_seeds if prior_seeds is not None else list(range(len(members)))
            if len(seeds) != len(members):
                raise ValueError(f"prior_seeds needs one seed per member; got {len(seeds)} for {len(members)}")
            self.priors = [prior_network(mod, s) for mod, s in zip(modules, seeds)]
            # p_k at each of member k's rows' s and s' is fixed: computed once, (sum N, A) each
            self.prior_obs, self.prior_next = (torch.cat([self._prior_at(k, m.sampler.table[:, self.slices[i]])
                                                          for k, m in enumerate(members)]) for i in (0, 1))

    @property
    def k(self) -> int:
        return len(self.members)

    def step(self, indices: torch.Tensor) -> torch.Tensor:
        """One update of every member; ``indices`` (K, B) index each member's own transitions. Returns (K,) losses."""
        obs, actions, y = self.regression_targets(indices)
        q = self._q(self.params, self.buffers, obs)
        if self.priors:
            q = q + self.prior_scale * self.prior_obs.index_select(0, (indices + self.offsets).reshape(-1)).reshape(q.shape)
        q = q.gather(2, actions.long())  # (K, B, 1)
        diff = y - q
        if self.loss == "squared":
            per = 0.5 * diff**2
        else:
            per = torch.where(diff.detach().abs() < 1.0, 0.5 * diff**2, diff.abs() - 0.5)
        losses = per.mean(dim=(1, 2))  # (K,)
        self.optim.zero_grad()
        losses.sum().backward()
        self.optim.step()
        if self.lr_scheduler is not None:
            self.lr_scheduler.step()
        if self.tau is not None:  # d3rlpy's soft_sync after every step (target_update_interval 1)
            with torch.no_grad():
                for name, p in self.params.items():
                    self.target[name].mul_(1 - self.tau).add_(self.tau * p)
        elif self.grad_step % self.interval == 0:
            with torch.no_grad():
                for name, p in self.params.items():
                    self.target[name].copy_(p)
        self.grad_step += 1
        return losses.detach()

    def regression_targets(self, indices: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Each member's minibatch (``indices`` (K, B)) and its regression target: (obs, actions, y (K, B, 1))."""
        k, b = indices.shape
        flat = (indices + self.offsets).reshape(-1)
        rows = self.table.index_select(0, flat)
        obs, next_obs, actions, _, rewards, terminals = (rows[:, s].reshape(k, b, -1) for s in self.slices)
        served = self.next_target.index_select(0, flat)
        with torch.no_grad():
            if self.pessimism > 0:
                v_next = self._pessimistic_next_values(next_obs, served)
            else:
                q_next = self._q(self.target, self.buffers, next_obs)  # (K, B, A)
                if self.priors:
                    q_next = q_next + self.prior_scale * self.prior_next.index_select(0, flat).reshape(q_next.shape)
                if served.dim() == 1:  # a deterministic policy's actions
                    v_next = q_next.gather(2, served.reshape(k, b, 1).long())
                else:  # pi(a | s'): the expected target
                    v_next = (q_next * served.reshape(k, b, -1)).sum(dim=2, keepdim=True)
        return obs, actions, rewards + self.gamma * v_next * (1 - terminals)

    def next_values(self, next_obs: torch.Tensor, served: torch.Tensor) -> torch.Tensor:  # -> (J nets, K, B)
        """V_j(s') of every target network j on every member k's s' batch: ``next_obs`` (K, B, D); ``served``
        pi(s') as in ``step``, (K * B,) actions or (K * B, A) probabilities."""
        k, b = next_obs.shape[:2]
        flat = next_obs.reshape(1, k * b, -1).expand(self.k, -1, -1)  # every net sees every member's batch
        q = self._q(self.target, self.buffers, flat).reshape(self.k, k, b, -1)  # (J, K, B, A)
        if served.dim() == 1:  # a deterministic policy's actions
            return q.gather(3, served.reshape(1, k, b, 1).long().expand(self.k, -1, -1, 1)).squeeze(3)
        return (q * served.reshape(1, k, b, -1)).sum(dim=3)  # sum_a pi(a | s') Q_j(s', a)

    def _pessimistic_next_values(self, next_obs: torch.Tensor, served: torch.Tensor) -> torch.Tensor:  # (K, B, 1)
        v = self.next_values(next_obs, served)  # (J, K, B)
        mean, std = v.mean(dim=0), v.std(dim=0, correction=0)
        return (mean - self.pessimism * std).unsqueeze(2)

    def _q(self, params: dict, buffers: dict, x: torch.Tensor) -> torch.Tensor:  # (K, B, D) -> (K, B, A)
        if self._layers is None:
            return self._vmapped(params, buffers, x)
        for weight, bias, after in self._layers:  # y_k = x_k W_k^T + b_k, the K members in one batched matmul
            x = torch.baddbmm(params[bias].unsqueeze(1), x, params[weight].transpose(1, 2))
            if after is not None:
                x = torch.relu(x)
            if after and after.startswith("relu+ln:"):  # LayerNorm, each member with its own gain and shift
                ln = after.split(":", 1)[1]
                x = F.layer_norm(x, x.shape[-1:], eps=1e-5) * params[f"{ln}.weight"].unsqueeze(1) \
                    + params[f"{ln}.bias"].unsqueeze(1)
        return x

    def _prior_at(self, k: int, x: torch.Tensor) -> torch.Tensor:  # member k's p_k(x, .), (n, D) -> (n, A)
        with torch.no_grad():
            return torch.cat([self.priors[k](x[i:i + _CHUNK]) for i in range(0, max(len(x), 1), _CHUNK)])

    def q_values(self, observations: torch.Tensor) -> torch.Tensor:  # (n, D) -> (K, n, A)
        with torch.no_grad():
            q = self._q(self.params, self.buffers, observations.expand(self.k, -1, -1))
            if self.priors:
                q = q + self.prior_scale * torch.stack([self._prior_at(k, observations) for k in range(self.k)])
            return q

    def write_back(self) -> None:
        """Each member's weights (online and target) into its d3rlpy DiscreteFQE, and the grad step."""
        with torch.no_grad():
            for i, m in enumerate(self.members):
                modules = m.fqe.impl.modules
                for stacked, module in ((self.params, modules.q_funcs[0]), (self.target, modules.targ_q_funcs[0])):
                    for name, p in module.named_parameters():
                        p.copy_(stacked[f"q.{name}"][i])
                m.fqe.set_grad_step(self.grad_step)
        if self.priors:  # fold beta * p_k into member k's d3rlpy networks, online and target
            from rlformulate.ope.fqe.prior import fold_prior

            for m, prior in zip(self.members, self.priors):
                for module in (m.fqe.impl.modules.q_funcs[0], m.fqe.impl.modules.targ_q_funcs[0]):
                    fold_prior(module, prior, self.prior_scale)


def _initial_targets(policy, initial_observations: np.ndarray):
    """What V(s0) is read with: pi(s0) actions (n0,) or pi(. | s0) probabilities (n0, A)."""
    from rlformulate.ope.fqe.expected import is_stochastic

    obs = np.asarray(initial_observations, dtype=np.float32)
    if is_stochastic(policy):
        with torch.no_grad():
            return policy.target_action_probs(torch.as_tensor(obs)).to(torch.float64)
    return torch.as_tensor(np.asarray(policy.predict(obs), dtype=np.int64))


def _values(q: torch.Tensor, targets: torch.Tensor) -> np.ndarray:  # (K, n0, A) -> (K, n0)
    q = q.to(torch.float64)
    if targets.dim() == 1:
        return q.gather(2, targets[None, :, None].expand(q.shape[0], -1, 1)).squeeze(2).numpy()
    return (q * targets[None]).sum(dim=2).numpy()


def fit_fqe_batched(
    policy,  # ProjectedPolicy (or a stochastic policy) over the union space
    datasets: list,  # K d3rlpy MDPDatasets: member k's bootstrap resample
    cfg: FQEConfig,
    gamma: float,
    seeds: list[int],  # member k's seed, as its sequential fit's
    initial_observations: np.ndarray,  # (n0, D)
    logger_adapter=None,
    label: str = "fqe",
    show_progress: bool = False,  # epoch lines are logged instead of bars
):
    """Fit K FQE members together. Returns (the K fitted DiscreteFQEs, curves (K, epochs) of mean V(s0)).

    Member k equals ``fit_fqe(policy, datasets[k], cfg, gamma, seeds[k], ...)`` up to float rounding.
    """
    from d3rlpy.logging import D3RLPyLogger, NoopAdapterFactory

    from rlformulate.ope.fqe.build import make_fqe
    from rlformulate.training.epochs import check_finite

    if len(datasets) != len(seeds) or not datasets:
        raise ValueError(f"fit_fqe_batched needs one seed per dataset; got {len(datasets)} and {len(seeds)}")
    members = [_Member(make_fqe(policy, cfg, gamma), ds, s) for ds, s in zip(datasets, seeds)]
    model = BatchedFQE(members, gamma, cfg.learning_rate, cfg.target_update_interval, loss=cfg.loss,
                       tau=cfg.target_tau, weight_decay=cfg.weight_decay, pessimism=cfg.pessimism,
                       cosine_steps=cfg.n_steps if cfg.lr_schedule == "cosine" else None,
                       prior_scale=cfg.prior_scale, prior_seeds=seeds)
    logger = D3RLPyLogger(algo=members[0].fqe, adapter_factory=logger_adapter or NoopAdapterFactory(),
                          experiment_name="fqe", n_steps_per_epoch=cfg.n_steps_per_epoch, with_timestamp=False)
    init_obs = torch.as_tensor(np.asarray(initial_observations, dtype=np.float32))
    init_targets = _initial_targets(policy, initial_observations)
    n_epochs = cfg.n_steps // cfg.n_steps_per_epoch
    log = EpochLog(f"{label} [batched x{model.k}]", n_epochs, cfg.n_steps_per_epoch)
    curves = []
    total_step = 0
    for epoch in range(1, n_epochs + 1):
        started = time.perf_counter()
        indices = torch.as_tensor(np.stack([m.draw(cfg.n_steps_per_epoch, cfg.batch_size) for m in members], axis=1))
        losses = torch.stack([model.step(indices[i]) for i in range(cfg.n_steps_per_epoch)])  # (steps, K)
        total_step += cfg.n_steps_per_epoch
        mean_loss = losses.mean(dim=0).tolist()
        check_finite("FQE", epoch, {f"loss.{i}": v for i, v in enumerate(mean_loss)})
        logger.add_metric("loss", mean_loss[0])  # member 0's epoch-mean loss, as its sequential fit logs it
        logger.add_metric("time_step", (time.perf_counter() - started) / cfg.n_steps_per_epoch)
        metrics = logger.commit(epoch, total_step)
        curves.append(_values(model.q_values(init_obs), init_targets).mean(axis=1))
        log(epoch, metrics, f", mean V(s0)={curves[-1][0]:.2f} (member 1)")
    logger.close()
    model.write_back()
    return [m.fqe for m in members], np.stack(curves, axis=1) if curves else np.zeros((model.k, 0))
