"""Speed and quality benchmarks, run as ``daft-bench GROUP NAME`` (see ``benchmarks/cli.py``)."""
