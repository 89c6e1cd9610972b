"""Fitted Q Evaluation, all of it in one place.

- ``fit``: d3rlpy's DiscreteFQE on the union space, a bootstrap ensemble of fits, V(s0);
- ``batched``: the bootstrap ensemble's K fits trained together in one stacked model;
- ``build``: an unfitted DiscreteFQE from our settings;
- ``expected``: the expected-value target for stochastic target policies;
- ``convergence``: whether V(s0) still moves over the last epochs;
- ``qmodel``: a fitted FQE as the Q-model of the DM and DR estimators.

Nothing is imported here, so that ``import rlformulate.ope.fqe`` costs nothing until it is used.
"""
