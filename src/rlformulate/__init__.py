"""rlformulate: formulate RL problems (state space, reward) from logged data via OPE."""
__version__ = "0.1.0"
