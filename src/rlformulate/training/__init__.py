"""Offline training: d3rlpy's DiscreteCQL (``cql``), the checked epoch loop (``epochs``) and the fast path (``fast``)."""
