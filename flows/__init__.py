"""Prefect flows, one per study kind, installed as ``rlformulate.flows``.

- ``state_space``, ``reward``, ``ope_quality``: one ``@flow`` per kind, readable top to bottom;
- ``runtime``: the task runners and the local Prefect API shared by worker processes;
- ``run``: the run path of ``rlformulate run`` / ``rerun`` (signals, KILLED runs, the printed table);
- ``settings``: Prefect's embedded defaults, set before Prefect is imported.

Each study kind names its flow in its registration (``rlformulate.studies.<kind>``).
"""
