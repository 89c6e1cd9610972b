"""d3rlpy's offline training loop (``QLearningAlgoBase.fitter``) with batches from ``TransitionSampler``.

Everything that defines the algorithm stays d3rlpy's: the impl's ``update`` (``inner_update``:
losses, optimizer step, target-network sync when ``grad_step % target_update_interval == 0``), the
grad-step counter, the scalers, the logger (``D3RLPyLogger``: the same adapter calls, the same
per-epoch means, the same ``time_*`` metrics). What changes is how the work is done, not what:

- the batch comes from one preallocated tensor (``TransitionSampler``) instead of being built
  transition by transition and copied from numpy on every step;
- ``SharedForward``: a repeated forward pass of the online Q-network on the same batch within one
  update is computed once. DiscreteCQL's loss evaluates ``Q(s)`` twice, in the TD error and in
  the logsumexp term; sharing the output gives the same losses and gradient (the two paths'
  gradients are summed at the output instead of at the weights: equal up to float rounding);
- ``FusedAdam``: Adam runs as PyTorch's fused CPU kernel, the same optimizer with the same
  hyperparameters and state (d3rlpy's default single-tensor Adam was a quarter of a step);
- ``TargetPolicyActions`` (FQE): the evaluated policy is fixed while FQE trains, so its greedy
  action on every transition's next observation is computed once, through the same policy
  object (``ProjectedPolicy``), instead of on every step.

``share_forward=False, fused_adam=False`` leaves only the sampling change: from the same seed the
losses and weights are then bit-identical to stock ``fit``'s (tests/fast/test_training.py).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator

import numpy as np
import torch
from tqdm.auto import tqdm

from rlformulate.fast.sampler import TransitionSampler, UnsupportedDataset


def fast_fitter(
    algo,  # d3rlpy QLearningAlgoBase (DiscreteCQL, DiscreteFQE, ...)
    dataset,  # d3rlpy ReplayBuffer / MDPDataset
    n_steps: int,
    n_steps_per_epoch: int = 10000,
    experiment_name: str | None = None,
    with_timestamp: bool = True,
    logger_adapter=None,  # d3rlpy LoggerAdapterFactory; Noop when None
    show_progress: bool = True,
    save_interval: int = 1,
    share_forward: bool = True,
    fused_adam: bool = True,
    precompute_target_actions: bool = True,
) -> Iterator[tuple[int, dict[str, float]]]:
    """Like ``algo.fitter(dataset, ...)`` with ``LoggingStrategy.EPOCH``: yields (epoch, epoch-mean metrics)."""
    from d3rlpy.algos.utility import assert_action_space_with_dataset, build_scalers_with_transition_picker
    from d3rlpy.base import save_config
    from d3rlpy.logging import D3RLPyLogger, NoopAdapterFactory

    if algo.need_returns_to_go:
        raise UnsupportedDataset(f"{type(algo).__name__} needs returns-to-go; train with trainer='d3rlpy'")

    # the fitter's preamble, in its order (the shape probe draws one index, as stock does)
    assert_action_space_with_dataset(algo, dataset.dataset_info)
    build_scalers_with_transition_picker(algo, dataset)
    if algo.impl is None:
        shape = dataset.sample_transition().observation_signature.shape
        algo.create_impl(shape[0] if len(shape) == 1 else shape, dataset.dataset_info.action_size)
    logger = D3RLPyLogger(
        algo=algo,
        adapter_factory=logger_adapter or NoopAdapterFactory(),
        experiment_name=experiment_name or type(algo).__name__,
        n_steps_per_epoch=n_steps_per_epoch,
        with_timestamp=with_timestamp,
    )
    save_config(algo, logger)
    sampler = TransitionSampler.for_algo(algo, dataset)
    impl = algo.impl
    shared = SharedForward(impl.modules.q_funcs if share_forward else [])
    fused = FusedAdam(impl.modules if fused_adam else None)
    targets = TargetPolicyActions(impl if precompute_target_actions else None, sampler)
    try:
        n_epochs = n_steps // n_steps_per_epoch
        total_step = 0
        for epoch in range(1, n_epochs + 1):
            epoch_loss: dict[str, list[float]] = defaultdict(list)
            indices = sampler.draw_indices(n_steps_per_epoch, algo.config.batch_size)  # in stock's order
            steps = tqdm(range(n_steps_per_epoch), disable=not show_progress, desc=f"Epoch {epoch}/{n_epochs}")
            for itr in steps:
                with logger.measure_time("step"):
                    with logger.measure_time("sample_batch"):
                        batch = sampler.batch(indices[itr])
                        targets.prepare(indices[itr], batch)
                    with logger.measure_time("algorithm_update"):
                        # QLearningAlgoBase.update without the numpy -> torch conversion
                        loss = impl.update(batch, algo.grad_step)
                        algo.set_grad_step(algo.grad_step + 1)
                        shared.clear()
                    for name, val in loss.items():
                        logger.add_metric(name, val)
                        epoch_loss[name].append(val)
                    if show_progress and itr % 10 == 0:
                        steps.set_postfix({k: np.mean(v) for k, v in epoch_loss.items()})
                total_step += 1
            metrics = logger.commit(epoch, total_step)
            if epoch % save_interval == 0:
                logger.save_model(total_step, algo)
            yield epoch, metrics
    finally:  # also when the caller stops early (TrainingDiverged)
        shared.remove()
        fused.remove()
        targets.remove()
    logger.close()


class SharedForward:
    """Within one update, a module called again on the same input returns its first output.

    Installed on the online Q-functions for the duration of training (``remove()`` restores their
    ``forward``). A call is served from the cache only if the input is the very same tensor object,
    unmodified, with the same grad mode, train/eval mode and parameter versions (any optimizer
    step or target sync bumps those); the loop also clears the cache after every update.
    """

    def __init__(self, modules):
        self._wrapped = []
        for module in modules:
            module.forward = _ForwardOnce(module, module.forward)
            self._wrapped.append(module)

    def clear(self) -> None:
        for module in self._wrapped:
            module.forward.clear()

    def remove(self) -> None:
        for module in self._wrapped:
            del module.forward  # the instance attribute; the class's forward shows through again
        self._wrapped = []


class _ForwardOnce:
    def __init__(self, module, forward):
        self._module, self._forward = module, forward
        self._params = list(module.parameters())
        self._input = self._state = self._output = None

    def clear(self) -> None:
        self._input = self._state = self._output = None

    def __call__(self, x, *args, **kwargs):
        if args or kwargs or not isinstance(x, torch.Tensor):
            return self._forward(x, *args, **kwargs)
        state = (x._version, torch.is_grad_enabled(), self._module.training, [p._version for p in self._params])
        if x is self._input and state == self._state:
            return self._output
        self._output = self._forward(x)
        self._input, self._state = x, state
        return self._output


class FusedAdam:
    """Swaps the torch Adam inside every d3rlpy ``OptimizerWrapper`` of ``modules`` for ``fused=True``.

    Same param groups, hyperparameters and state; ``remove()`` hands the state back to the
    original optimizer object. Optimizers that are not plain Adam, or that have a learning-rate
    scheduler (it holds the optimizer object), are left alone.
    """

    def __init__(self, modules):
        from d3rlpy.optimizers import OptimizerWrapper

        self._swapped = []
        wrappers = [] if modules is None else [v for v in vars(modules).values() if isinstance(v, OptimizerWrapper)]
        for wrapper in wrappers:
            old = wrapper.optim
            if type(old) is not torch.optim.Adam or wrapper._lr_scheduler is not None:
                continue
            if any(g.get(k) for g in old.param_groups for k in ("foreach", "capturable", "differentiable", "fused")):
                continue
            new = torch.optim.Adam([{k: v for k, v in g.items() if k != "fused"} for g in old.param_groups],
                                   fused=True)
            new.load_state_dict(old.state_dict())  # this also loads the saved groups' fused=None
            for g in new.param_groups:
                g["fused"] = True
            wrapper._optim = new
            self._swapped.append((wrapper, old))

    def remove(self) -> None:
        for wrapper, old in self._swapped:
            flags = [g.get("fused") for g in old.param_groups]
            old.load_state_dict(wrapper.optim.state_dict())
            for g, flag in zip(old.param_groups, flags):
                g["fused"] = flag
            wrapper._optim = old
        self._swapped = []


class TargetPolicyActions:
    """FQE's target actions ``pi(s')`` for every transition, computed once instead of on every step.

    d3rlpy's FQE update calls ``policy.predict_best_action(batch.next_observations)`` on every
    step, although the evaluated policy does not change while FQE trains. Installed in the FQE
    impl's place of that policy, this asks the same policy object (e.g. ``ProjectedPolicy``'s impl)
    once for the actions of all next observations, in chunks, and answers the update's call for a
    batch from that table; any other call goes to the policy. A no-op for other algorithms.
    Equal to the per-batch call up to float rounding of near-tied Q-values.
    """

    def __init__(self, impl, sampler: TransitionSampler, chunk: int = 4096):
        from d3rlpy.ope.torch.fqe_impl import FQEBaseImpl

        self._impl = impl if isinstance(impl, FQEBaseImpl) else None
        self._next = self._served = None
        if self._impl is None:
            return
        self._policy = impl._algo  # FQEBaseImpl keeps the evaluated policy's impl here (d3rlpy 2.8.1)
        x = sampler.scaled_next_observations()
        with torch.no_grad():
            self.actions = torch.cat([self._policy.predict_best_action(x[i : i + chunk])
                                      for i in range(0, len(x), chunk)])  # (N,)
        impl._algo = self

    def prepare(self, indices: torch.Tensor, batch) -> None:
        if self._impl is not None:
            self._next, self._served = batch.next_observations, self.actions.index_select(0, indices)

    def predict_best_action(self, x: torch.Tensor) -> torch.Tensor:
        if x is self._next:
            return self._served
        return self._policy.predict_best_action(x)

    def remove(self) -> None:
        if self._impl is not None:
            self._impl._algo = self._policy
            self._impl = None
