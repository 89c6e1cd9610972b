"""The logged table and where it comes from.

- ``table``: the canonical logged table (``LoggedDataset``): loading, validation, fingerprint, conversion to d3rlpy;
- ``sources``: a built-in collector (cached) or the user's file, opened as a logged table;
- ``user_files``: your own CSV or Parquet file, its column roles read into the table;
- ``minari_source``: a local Minari dataset as a logged table;
- ``schemas``: the schema a study's dataset will have, known before training;
- ``export``: a logged table written out with its schema (``rlformulate export``).
"""
