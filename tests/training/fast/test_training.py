"""The fast path trains d3rlpy's algorithms to the same losses, through the same logger calls."""

import numpy as np
import pytest
import torch

from rlformulate.config.sections import CQLConfig, FQEConfig
from rlformulate.ope.fqe.fit import fit_fqe
from rlformulate.policies.wrappers import ProjectedPolicy
from rlformulate.training.cql import fit_cql
from rlformulate.training.epochs import TrainingDiverged
from rlformulate.training.fast import fast_fitter
from rlformulate.training.fast.loop import SharedForward

D_UNION, ACTIONS = 5, 3
SUBSET = np.array([0, 2, 3])


def synthetic(n=3000, dim=D_UNION, seed=0, reward_scale=1.0):
    """Random episodes of 20-80 steps, alternating terminal and timeout ends."""
    from d3rlpy.dataset import MDPDataset

    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, dim)).astype(np.float32)
    actions = rng.integers(0, ACTIONS, size=(n, 1))
    rewards = (reward_scale * (obs[:, :1] + 0.1 * rng.normal(size=(n, 1)))).astype(np.float32)
    terminals, timeouts = np.zeros(n, np.float32), np.zeros(n, np.float32)
    end, k = -1, 0
    while True:
        end += int(rng.integers(20, 80))
        if end >= n - 1:
            break
        (terminals if k % 2 else timeouts)[end], k = 1.0, k + 1
    terminals[-1] = 1.0
    return MDPDataset(obs, actions, rewards, terminals, timeouts, action_size=ACTIONS)


class Recorder:
    """A d3rlpy LoggerAdapter(Factory) that records every call."""

    def __init__(self):
        self.calls = []

    def create(self, algo, experiment_name, n_steps_per_epoch):
        self.calls.append(("create", experiment_name, n_steps_per_epoch))
        return self

    def write_params(self, params):
        self.calls.append(("write_params", sorted(params)))

    def before_write_metric(self, epoch, step):
        self.calls.append(("before", epoch, step))

    def write_metric(self, epoch, step, name, value):
        self.calls.append(("metric", epoch, step, name, value))

    def after_write_metric(self, epoch, step):
        self.calls.append(("after", epoch, step))

    def save_model(self, epoch, algo):
        self.calls.append(("save_model", epoch))

    def watch_model(self, epoch, step):
        self.calls.append(("watch", epoch, step))

    def close(self):
        self.calls.append(("close",))

    def shape(self):
        """Calls with metric values dropped and ``time_*`` metrics kept by name only."""
        return [c[:4] if c[0] == "metric" else c for c in self.calls]

    def losses(self):
        return {(c[1], c[3]): c[4] for c in self.calls if c[0] == "metric" and not c[3].startswith("time_")}


CQL = dict(n_steps=300, n_steps_per_epoch=100, batch_size=32, hidden_units=[32, 32], target_update_interval=50,
           learning_rate=3e-4)
FQE = dict(n_steps=300, n_steps_per_epoch=100, batch_size=32, hidden_units=[32, 32], target_update_interval=50,
           learning_rate=3e-4)


def train_cql(trainer, dataset, recorder=None):
    return fit_cql(dataset, CQLConfig(**CQL, trainer=trainer), 0.99, seed=3, logger_adapter=recorder)


def test_fast_fitter_with_sampling_only_is_bit_identical_to_d3rlpys_fitter():
    import d3rlpy

    from rlformulate.training.epochs import encoder_factory

    ds = synthetic(n=1500, dim=D_UNION)
    runs = []
    for kind in ("stock", "fast"):
        d3rlpy.seed(7)
        algo = d3rlpy.algos.DiscreteCQLConfig(batch_size=32, target_update_interval=30, learning_rate=3e-4,
                                              encoder_factory=encoder_factory([32, 32])).create(device="cpu:0")
        kw = dict(n_steps=200, n_steps_per_epoch=50, experiment_name="x", with_timestamp=False,
                  logger_adapter=d3rlpy.logging.NoopAdapterFactory(), show_progress=False, save_interval=10**9)
        epochs = algo.fitter(ds, **kw) if kind == "stock" else fast_fitter(algo, ds, share_forward=False, fused_adam=False, **kw)
        metrics = [{k: v for k, v in m.items() if not k.startswith("time_")} for _, m in epochs]
        runs.append((metrics, [p.detach().clone() for p in algo.impl.q_function.parameters()], algo.grad_step))
    (m_stock, w_stock, g_stock), (m_fast, w_fast, g_fast) = runs
    assert m_fast == m_stock and g_fast == g_stock == 200
    assert all(torch.equal(a, b) for a, b in zip(w_fast, w_stock))


def test_fit_cql_fast_reaches_stock_losses_through_the_same_logger_calls():
    ds = synthetic()
    stock_log, fast_log = Recorder(), Recorder()
    stock = train_cql("d3rlpy", ds, stock_log)
    fast = train_cql("fast", ds, fast_log)
    assert fast_log.shape() == stock_log.shape()  # same adapter calls, epochs, steps and metric names
    want, got = stock_log.losses(), fast_log.losses()
    assert set(got) == {(e, k) for e in (1, 2, 3) for k in ("loss", "td_loss", "conservative_loss")}
    for key, value in want.items():  # the shared Q(s) forward and fused Adam only change float rounding
        assert got[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
    obs = np.random.default_rng(1).normal(size=(200, D_UNION)).astype(np.float32)
    assert np.allclose(fast.predict_value(obs, fast.predict(obs)), stock.predict_value(obs, stock.predict(obs)),
                       rtol=1e-3, atol=1e-4)
    assert "forward" not in vars(fast.impl.q_function[0])  # the shared forward was removed after training


def test_fit_fqe_fast_matches_stock_through_the_projected_policy():
    union = synthetic(dim=D_UNION)
    algo = train_cql("fast", synthetic(dim=len(SUBSET), seed=4))
    policy = ProjectedPolicy(algo, SUBSET)
    init = union.episodes[0].observations[:1].repeat(4, axis=0) + np.arange(4, dtype=np.float32)[:, None] * 0.1
    results = {}
    for trainer in ("d3rlpy", "fast"):
        log = Recorder()
        fqe, curve = fit_fqe(policy, union, FQEConfig(**FQE, trainer=trainer), 0.99, seed=5,
                             initial_observations=init, logger_adapter=log)
        results[trainer] = (fqe, curve, log)
    (_, c_stock, l_stock), (fqe, c_fast, l_fast) = results["d3rlpy"], results["fast"]
    assert len(c_fast) == 3 and c_fast == pytest.approx(c_stock, rel=1e-4, abs=1e-6)  # fused Adam: rounding only
    assert l_fast.shape() == l_stock.shape()
    for key, value in l_stock.losses().items():
        assert l_fast.losses()[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
    assert fqe.algo is policy and fqe.impl._algo is policy.impl  # FQE evaluated the projected policy, restored


def test_precomputed_target_actions_are_the_policys_actions_on_each_batch():
    from d3rlpy.ope import DiscreteFQE
    from d3rlpy.ope import FQEConfig as D3FQEConfig

    from rlformulate.training.epochs import encoder_factory
    from rlformulate.training.fast import TransitionSampler
    from rlformulate.training.fast.loop import TargetPolicyActions

    union = synthetic(dim=D_UNION)
    policy = ProjectedPolicy(train_cql("fast", synthetic(dim=len(SUBSET), seed=4)), SUBSET)
    fqe = DiscreteFQE(algo=policy, config=D3FQEConfig(encoder_factory=encoder_factory([32, 32])), device="cpu:0")
    fqe.create_impl((D_UNION,), ACTIONS)
    sampler = TransitionSampler(union)
    targets = TargetPolicyActions(fqe.impl, sampler, chunk=1000)
    assert fqe.impl._algo is targets
    np.random.seed(0)
    for _ in range(20):
        idx = sampler.draw_indices(64)
        batch = sampler.batch(idx)
        targets.prepare(idx, batch)
        served = fqe.impl._algo.predict_best_action(batch.next_observations)
        assert torch.equal(served, policy.impl.predict_best_action(batch.next_observations))
        other = batch.next_observations.clone()  # any other input goes to the policy itself
        assert torch.equal(fqe.impl._algo.predict_best_action(other), policy.impl.predict_best_action(other))
    assert len(set(targets.actions.tolist())) > 1  # a policy that always says 0 would prove nothing
    targets.remove()
    assert fqe.impl._algo is policy.impl


def test_fast_path_keeps_the_nan_guard():
    ds = synthetic(n=600, reward_scale=np.inf)
    with pytest.raises(TrainingDiverged, match="CQL diverged at epoch 1"):
        train_cql("fast", ds)


class _Impl:
    """The two attributes SharedForward uses of a d3rlpy impl: ``modules.q_funcs`` and ``compute_loss``."""

    def __init__(self, net):
        self.modules = type("Modules", (), {"q_funcs": [net]})()

    def compute_loss(self, x, y):
        net = self.modules.q_funcs[0]
        return net(x), net(x), net(y)


def test_shared_forward_serves_the_same_input_within_one_compute_loss_call():
    net = torch.nn.Linear(3, 2)
    impl = _Impl(net)
    shared = SharedForward(impl)
    x = torch.randn(4, 3)
    first, again, other = impl.compute_loss(x, x.clone())
    assert again is first  # same tensor object within the call: the first output
    assert other is not first and torch.equal(other, first)  # equal values, other tensor: computed
    assert impl.compute_loss(x, x)[0] is not first  # the next call computes afresh (weights may have moved)
    assert net(x) is not net(x)  # outside compute_loss nothing is cached
    with torch.no_grad():
        net.weight.add_(1.0)
        assert not impl.compute_loss(x, x)[0].requires_grad
    out = impl.compute_loss(x, x)[0]
    assert out.requires_grad and not torch.equal(out, first)  # grad mode is part of the key; new weights used
    shared.remove()
    assert "forward" not in vars(net) and "compute_loss" not in vars(impl)
    a, b, _ = impl.compute_loss(x, x)
    assert a is not b


def test_shared_forward_is_a_no_op_when_disabled():
    net = torch.nn.Linear(3, 2)
    impl = _Impl(net)
    SharedForward(impl, enabled=False)
    assert "forward" not in vars(net) and "compute_loss" not in vars(impl)


def test_fused_adam_is_used_while_training_and_hands_its_state_back():
    import d3rlpy

    from rlformulate.training.epochs import encoder_factory

    d3rlpy.seed(0)
    algo = d3rlpy.algos.DiscreteCQLConfig(batch_size=16, encoder_factory=encoder_factory([8])).create(device="cpu:0")
    epochs = fast_fitter(algo, synthetic(n=400), n_steps=40, n_steps_per_epoch=20, show_progress=False)
    next(epochs)
    wrapper = algo.impl.modules.optim
    assert wrapper.optim.param_groups[0]["fused"] is True and algo.impl.q_function[0].forward.__class__.__name__ == "_ForwardOnce"
    fused = wrapper.optim
    for _ in epochs:
        pass
    original = wrapper.optim
    assert original is not fused and not original.param_groups[0]["fused"]
    assert all(s["step"].item() == 40 for s in original.state.values())  # Adam's moments and step came back
    assert all(torch.equal(original.state[p]["exp_avg"], fused.state[p]["exp_avg"]) for p in original.state)


def test_fused_adam_follows_a_learning_rate_schedule_and_hands_it_back():
    """With d3rlpy's cosine scheduler (FQE's ``lr_schedule: cosine``) Adam is fused too, and the lr follows the
    schedule: lr0 (1 + cos(pi t / 80)) / 2 after t of T_max 80 steps, t = 20 while it trains and 40 on the optimizer
    handed back."""
    import math

    import d3rlpy
    from d3rlpy.optimizers import AdamFactory, CosineAnnealingLRFactory

    from rlformulate.training.epochs import encoder_factory

    d3rlpy.seed(0)
    optim = AdamFactory(lr_scheduler_factory=CosineAnnealingLRFactory(T_max=80))
    algo = d3rlpy.algos.DiscreteCQLConfig(batch_size=16, learning_rate=1e-3, optim_factory=optim,
                                          encoder_factory=encoder_factory([8])).create(device="cpu:0")
    epochs = fast_fitter(algo, synthetic(n=400), n_steps=40, n_steps_per_epoch=20, show_progress=False)
    next(epochs)
    wrapper = algo.impl.modules.optim
    assert wrapper.optim.param_groups[0]["fused"] is True and wrapper._lr_scheduler.optimizer is wrapper.optim
    lr_half_way = 1e-3 * (1 + math.cos(math.pi * 20 / 80)) / 2
    assert wrapper.optim.param_groups[0]["lr"] == pytest.approx(lr_half_way, rel=1e-9)
    for _ in epochs:
        pass
    original = wrapper.optim
    assert not original.param_groups[0]["fused"] and wrapper._lr_scheduler.optimizer is original
    assert original.param_groups[0]["lr"] == pytest.approx(1e-3 * (1 + math.cos(math.pi * 40 / 80)) / 2, rel=1e-9)
    assert wrapper._lr_scheduler.last_epoch == 40
    assert all(s["step"].item() == 40 for s in original.state.values())
