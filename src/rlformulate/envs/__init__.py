"""Built-in simulators. Importing this package registers ``rlformulate/MATB-v0`` with gymnasium."""

import rlformulate.envs.matb  # noqa: F401  (registers rlformulate/MATB-v0)
