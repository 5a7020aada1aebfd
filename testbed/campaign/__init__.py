"""Failure-coverage campaigns (SPEC sect. 5, 6, 6a; thesis Table 6.3).

plan.py (settings, symmetry classes, runs) -> runner.py (worker processes,
results.jsonl) -> summary.py (coverage) -> report.py (tables, plots);
cli.py adds `tfr-hil campaign` and `tfr-hil report`.
"""

from testbed.campaign.cli import add_parser

__all__ = ["add_parser"]
