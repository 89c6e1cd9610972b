"""One execution of a study: its MLflow parent run and record (``execution``, ``record``), a child run
per candidate (``child_runs``), the fan-in that writes ``result.json`` (``fan_in``), and workers that
share no disk with the flow (``remote_workers``)."""
