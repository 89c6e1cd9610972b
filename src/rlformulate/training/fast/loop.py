"""d3rlpy's offline training loop (``QLearningAlgoBase.fitter``) with batches from ``TransitionSampler``.

Everything that defines the algorithm stays d3rlpy's: the impl's ``update`` (``inner_update``:
losses, optimizer step, target-network sync when ``grad_step % target_update_interval == 0``), the
grad-step counter, the scalers, the logger (``D3RLPyLogger``: the same adapter calls, the same
per-epoch means, the same ``time_*`` metrics). What changes is how the work is done, not what:

- the batch comes from one preallocated tensor (``TransitionSampler``) instead of being built
  transition by transition and copied from numpy on every step;
- ``SharedForward``: a repeated forward pass of the online Q-network on the same batch within one
  ``compute_loss`` call is computed once. DiscreteCQL's loss evaluates ``Q(s)`` twice, in the TD
  error and in the logsumexp term; sharing the output gives the same losses and gradient (the
  two paths' gradients are summed at the output instead of at the weights: equal up to float
  rounding);
- ``FusedAdam``: Adam runs as PyTorch's fused CPU kernel, the same optimizer with the same
  hyperparameters and state (d3rlpy's default single-tensor Adam was a quarter of a step);
- ``TargetPolicyActions`` (FQE): the evaluated policy is fixed while FQE trains, so its greedy
  action on every transition's next observation is computed once, through the same policy
  object (``ProjectedPolicy``), instead of on every step;
- ``CompiledLosses`` (``compile=True``): the impl's own ``compute_target`` and ``compute_loss``
  run through ``torch.compile``, as d3rlpy's ``compile_graph`` does on CUDA. The traced code is
  d3rlpy's; the compiled kernels round differently. It costs a one-off compile (about 15 s cold,
  3 s from inductor's on-disk cache), so it pays off on long fits only (docs/performance.md).

``share_forward=False, fused_adam=False`` leaves only the sampling change: from the same seed the
losses and weights are then bit-identical to stock ``fit``'s (tests/training/fast/test_training.py).
"""

from __future__ import annotations

import logging
from collections import defaultdict
from collections.abc import Iterator

import numpy as np
import torch
from tqdm.auto import tqdm

from rlformulate.training.fast.sampler import TransitionSampler, UnsupportedDataset

LOG = logging.getLogger("rlformulate")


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
    compile: bool = False,
) -> Iterator[tuple[int, dict[str, float]]]:
    """Like ``algo.fitter(dataset, ...)`` with ``LoggingStrategy.EPOCH``: yields (epoch, epoch-mean metrics)."""
    from d3rlpy.algos.utility import (
        assert_action_space_with_dataset,
        build_scalers_with_transition_picker,
    )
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
    compiled = CompiledLosses(impl, compile)  # first, so that the shared forward is traced into the graph
    shared = SharedForward(impl, share_forward)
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
        compiled.remove()
        fused.remove()
        targets.remove()
    logger.close()


_MISSING = object()


class _Attribute:
    """Sets an instance attribute of an object for the duration of training; ``restore()`` undoes it."""

    def __init__(self, obj, name: str, value):
        self._obj, self._name = obj, name
        self._saved = vars(obj).get(name, _MISSING)  # an earlier installer's value, if any
        setattr(obj, name, value)

    def restore(self) -> None:
        if self._saved is _MISSING:
            delattr(self._obj, self._name)  # the class's attribute shows through again
        else:
            setattr(self._obj, self._name, self._saved)


class CompiledLosses:
    """The impl's own ``compute_target`` and ``compute_loss``, compiled with ``torch.compile``.

    This is what d3rlpy's ``compile_graph`` does on CUDA (``torch.compile`` of the impl's
    ``compute_grad``), minus the CUDA graph. The graph break at ``optim.zero_grad()`` and
    ``loss.backward()`` inside ``compute_grad`` is why the two methods are compiled instead:
    each becomes one graph (forward and AOT-compiled backward), and d3rlpy's ``inner_update``
    runs as written around them. If compiling fails (for example no C++ compiler), a warning
    says so and training goes on uncompiled.
    """

    def __init__(self, impl, enabled: bool):
        self._installed = []
        for name in ("compute_target", "compute_loss") if enabled else ():
            if callable(getattr(impl, name, None)):
                self._installed.append(_Attribute(impl, name, _Compiled(getattr(impl, name), name)))

    def remove(self) -> None:
        for attribute in reversed(self._installed):
            attribute.restore()
        if self._installed:
            # Dynamo keys its in-memory cache on the code object, which every impl of a class shares,
            # and guards on the impl's objects: each fit adds entries, and after 8 (its recompile
            # limit) later fits in the same process would silently run uncompiled. Clearing it here
            # keeps every fit compiled; the next one compiles from inductor's on-disk cache.
            torch.compiler.reset()
        self._installed = []


class _Compiled:
    def __init__(self, fn, name: str):
        self._eager, self._name = fn, name
        self._fn = torch.compile(fn)

    def __call__(self, *args, **kwargs):
        try:
            return self._fn(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - any compiler failure; the eager call re-raises real errors
            if self._fn is self._eager:
                raise
            LOG.warning("torch.compile of %s failed (%s: %s); training continues uncompiled",
                        self._name, type(exc).__name__, str(exc).splitlines()[0] if str(exc) else "")
            self._fn = self._eager
            return self._eager(*args, **kwargs)


class SharedForward:
    """Within one ``compute_loss`` call, a Q-function called again on the same tensor returns its first output.

    Installed on the online Q-functions for the duration of training (``remove()`` restores their
    ``forward`` and the impl's ``compute_loss``). The scope is one call of d3rlpy's
    ``compute_loss``: it reads the batch and the weights and changes neither, so within it an
    input is unchanged. Outside it nothing is cached, and the cache is cleared when it returns.
    A call is served from the cache only for the very same tensor object in the same grad and
    train/eval mode. The checks are plain Python, so ``torch.compile`` traces them
    (``CompiledLosses``): the compiled loss then has one forward pass and one backward pass for
    ``Q(s)`` as well.
    """

    def __init__(self, impl, enabled: bool = True):
        self._installed, self._memos = [], []
        if not enabled or not callable(getattr(impl, "compute_loss", None)):
            return
        for module in impl.modules.q_funcs:
            memo = _ForwardOnce(module, module.forward)
            self._memos.append(memo)
            self._installed.append(_Attribute(module, "forward", memo))
        inner = impl.compute_loss

        def compute_loss(*args, **kwargs):
            for memo in self._memos:
                memo.active = True
            try:
                return inner(*args, **kwargs)
            finally:
                self.clear()

        self._installed.append(_Attribute(impl, "compute_loss", compute_loss))

    def clear(self) -> None:
        for memo in self._memos:
            memo.clear()

    def remove(self) -> None:
        for attribute in reversed(self._installed):
            attribute.restore()
        self._installed, self._memos = [], []


class _ForwardOnce:
    def __init__(self, module, forward):
        self._module, self._forward = module, forward
        self.clear()

    def clear(self) -> None:
        self.active = False  # only within a compute_loss call
        self._input = self._output = self._grad = self._training = None

    def __call__(self, x, *args, **kwargs):
        if not self.active or args or kwargs or not isinstance(x, torch.Tensor):
            return self._forward(x, *args, **kwargs)
        if x is self._input and self._grad == torch.is_grad_enabled() and self._training == self._module.training:
            return self._output
        self._output = self._forward(x)
        self._input, self._grad, self._training = x, torch.is_grad_enabled(), self._module.training
        return self._output


class FusedAdam:
    """Swaps the torch Adam inside every d3rlpy ``OptimizerWrapper`` of ``modules`` for ``fused=True``.

    Same param groups, hyperparameters and state; ``remove()`` hands the state back to the
    original optimizer object. A learning-rate scheduler (d3rlpy's ``lr_scheduler_factory``, e.g.
    FQE's ``lr_schedule: cosine``) holds the optimizer object, so it is pointed at the fused one
    while it trains and back at the original after: it reads and writes each group's ``lr``, which
    the swap carries over (``initial_lr`` included). Optimizers that are not plain Adam are left alone.
    """

    def __init__(self, modules):
        from d3rlpy.optimizers import OptimizerWrapper

        self._swapped = []
        wrappers = [] if modules is None else [v for v in vars(modules).values() if isinstance(v, OptimizerWrapper)]
        for wrapper in wrappers:
            old = wrapper.optim
            if type(old) is not torch.optim.Adam:
                continue
            if any(g.get(k) for g in old.param_groups for k in ("foreach", "capturable", "differentiable", "fused")):
                continue
            new = torch.optim.Adam([{k: v for k, v in g.items() if k != "fused"} for g in old.param_groups],
                                   fused=True)
            new.load_state_dict(old.state_dict())  # this also loads the saved groups' fused=None
            for g in new.param_groups:
                g["fused"] = True
            wrapper._optim = new
            if wrapper._lr_scheduler is not None:
                wrapper._lr_scheduler.optimizer = _tracked_by_scheduler(new)
            self._swapped.append((wrapper, old))

    def remove(self) -> None:
        for wrapper, old in self._swapped:
            flags = [g.get("fused") for g in old.param_groups]
            old.load_state_dict(wrapper.optim.state_dict())
            for g, flag in zip(old.param_groups, flags):
                g["fused"] = flag
            wrapper._optim = old
            if wrapper._lr_scheduler is not None:
                wrapper._lr_scheduler.optimizer = old
        self._swapped = []


def _tracked_by_scheduler(optim: torch.optim.Optimizer) -> torch.optim.Optimizer:
    """Mark ``optim.step`` as a scheduler does when it is built on the optimizer (torch's ``LRScheduler``
    wraps it to check that the optimizer steps first), so the scheduler's first step does not warn that
    ``optimizer.step`` was overridden."""
    step = optim.step

    def tracked(*args, **kwargs):
        optim._opt_called = True
        return step(*args, **kwargs)

    tracked._wrapped_by_lr_sched = True
    optim.step = tracked
    return optim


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
