"""``compile=True``: d3rlpy's own loss code through torch.compile, to the same losses as eager."""

import logging

import numpy as np
import pytest
import torch

from rlformulate.config.sections import CQLConfig, FQEConfig
from rlformulate.ope.fqe.fit import fit_fqe
from rlformulate.policies.wrappers import ProjectedPolicy
from rlformulate.training.cql import fit_cql
from rlformulate.training.fast.loop import CompiledLosses, SharedForward
from tests.training.fast.test_training import (
    CQL,
    D_UNION,
    FQE,
    SUBSET,
    Recorder,
    synthetic,
)

pytestmark = pytest.mark.slow  # a cold inductor compile takes 10-20 s per graph


def graphs() -> int:
    """Graphs Dynamo has compiled in this process so far."""
    from torch._dynamo.utils import counters

    return counters["stats"]["unique_graphs"]


def cql(compile, dataset, recorder=None):
    return fit_cql(dataset, CQLConfig(**CQL, compile=compile), 0.99, seed=3, logger_adapter=recorder)


def test_compiled_cql_reaches_the_eager_losses_and_is_removed_after_training():
    ds = synthetic()
    eager_log, compiled_log = Recorder(), Recorder()
    eager = cql(False, ds, eager_log)
    before = graphs()
    compiled = cql(True, ds, compiled_log)
    assert graphs() - before == 2  # compute_target and compute_loss really ran compiled
    assert compiled_log.shape() == eager_log.shape()
    want, got = eager_log.losses(), compiled_log.losses()
    assert len(got) == 9
    for key, value in want.items():  # the compiled kernels round differently, nothing else
        assert got[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
    obs = np.random.default_rng(1).normal(size=(200, D_UNION)).astype(np.float32)
    assert np.allclose(compiled.predict_value(obs, compiled.predict(obs)), eager.predict_value(obs, eager.predict(obs)),
                       rtol=1e-3, atol=1e-4)
    assert not {"compute_loss", "compute_target"} & set(vars(compiled.impl))  # d3rlpy's methods again


def test_compiled_fqe_reaches_the_eager_curve():
    union = synthetic(dim=D_UNION)
    policy = ProjectedPolicy(cql(False, synthetic(dim=len(SUBSET), seed=4)), SUBSET)
    init = union.episodes[0].observations[:4]
    curves = {}
    for compile in (False, True):
        log, before = Recorder(), graphs()
        _, curve = fit_fqe(policy, union, FQEConfig(**FQE, compile=compile), 0.99, seed=5,
                           initial_observations=init, logger_adapter=log)
        curves[compile] = (curve, log.losses())
        assert graphs() - before == (2 if compile else 0)
    assert curves[True][0] == pytest.approx(curves[False][0], rel=1e-4, abs=1e-6)
    for key, value in curves[False][1].items():
        assert curves[True][1][key] == pytest.approx(value, rel=1e-4, abs=1e-6), key


def _matmuls(fn) -> int:
    from torch.profiler import profile

    with profile() as prof:
        fn()
    return sum(e.count for e in prof.key_averages() if e.key in ("aten::addmm", "aten::mm"))


@pytest.mark.parametrize("share", [True, False])
def test_the_compiled_cql_loss_runs_q_s_once_when_shared(share):
    import d3rlpy

    from rlformulate.training.epochs import encoder_factory
    from rlformulate.training.fast import TransitionSampler

    d3rlpy.seed(0)
    algo = d3rlpy.algos.DiscreteCQLConfig(batch_size=16, encoder_factory=encoder_factory([8])).create(device="cpu:0")
    ds = synthetic(n=400)
    algo.create_impl((D_UNION,), 3)
    impl = algo.impl
    compiled = CompiledLosses(impl, True)
    shared = SharedForward(impl, share)
    sampler = TransitionSampler(ds)
    batch = sampler.batch(sampler.draw_indices(16))
    q_tpn = impl.compute_target(batch)
    for _ in range(2):  # compile, then run
        impl.compute_loss(batch, q_tpn).loss.backward()
    # DiscreteCQL's loss evaluates Q(s) in the TD error and in the logsumexp term. The compiler
    # merges the two forward passes by itself (2 layers: 2 matmuls) but not their backward passes:
    # 3 matmuls (2 weight gradients, 1 input gradient) for one path, 6 for two
    assert _matmuls(lambda: impl.compute_loss(batch, q_tpn).loss.backward()) == (2 + 3 if share else 2 + 6)
    shared.remove()
    compiled.remove()
    assert not {"compute_loss", "compute_target"} & set(vars(impl))


def test_a_failing_compiler_warns_and_trains_uncompiled(monkeypatch, caplog):
    def broken(fn, **kwargs):
        def run(*args, **kw):
            raise RuntimeError("no C++ compiler")
        return run

    ds = synthetic(n=600)
    eager_log, fallback_log = Recorder(), Recorder()
    cql(False, ds, eager_log)
    monkeypatch.setattr(torch, "compile", broken)
    with caplog.at_level(logging.WARNING, logger="rlformulate"):
        cql(True, ds, fallback_log)
    assert fallback_log.losses() == eager_log.losses()  # the very same eager computation
    warnings = [r.getMessage() for r in caplog.records if "torch.compile" in r.getMessage()]
    assert len(warnings) == 2 and all("no C++ compiler" in w for w in warnings)  # compute_target, compute_loss


def test_compile_true_needs_the_fast_trainer():
    with pytest.raises(ValueError, match="compile: true needs trainer: fast"):
        CQLConfig(compile=True, trainer="d3rlpy")
    assert CQLConfig(n_steps=30_000).compiled and not CQLConfig(n_steps=29_999).compiled
    assert not FQEConfig(n_steps=10**6, trainer="d3rlpy").compiled and FQEConfig(compile=True).compiled


def test_every_fit_in_a_long_lived_worker_is_compiled():
    # Dynamo's cache is keyed on the (shared) code object, with a recompile limit of 8: without the
    # reset after each fit, the 9th fit of a worker process would silently run uncompiled.
    ds = synthetic(n=600)
    cfg = CQLConfig(**{**CQL, "n_steps": 20, "n_steps_per_epoch": 20}, compile=True)
    for seed in range(10):
        before = graphs()
        fit_cql(ds, cfg, 0.99, seed=seed)
        assert graphs() - before == 2, seed  # compute_target, compute_loss
