"""The file layer: input logs in, run folders out. The only layer that imports pandas/pyarrow.

- :func:`read_logs` reads long-format and mapped CSV/Parquet logs into a :class:`LogData`.
- :func:`write_run` writes a run folder atomically; :func:`write_table` / :func:`read_table`
  write and read one table.
"""

from kalnav_cli.io.logs import FileInfo, LogData, file_sha256, read_logs
from kalnav_cli.io.writers import read_table, write_run, write_table

__all__ = [
    "FileInfo",
    "LogData",
    "file_sha256",
    "read_logs",
    "read_table",
    "write_run",
    "write_table",
]
