"""Piecewise failure-case coverage through the campaign runner (SPEC 5, issue 4).

Singles only here (24 short runs, every combination simulated); doubles and
triples at 300 s are a command, not a test:
    tfr-hil campaign --controller piecewise --sizes 1,2,3 --all --announce-failures \
        --out out/campaign-piecewise-all --json
(measured: 12/12 singles, 18/66 doubles, 12/220 triples; 1/1, 3/7, 1/21 classes,
the thesis's 100 % / 42.8 % / 4.8 % of Table 6.3).
"""

import json

from testbed.cli import main


def test_single_failure_coverage_is_complete(capsys, tmp_path):
    """Thesis 4.3.1 / Table 6.3: the piecewise planner handles every single failure (the thesis's
    planner knows the failure: the oracle, --announce-failures)."""
    assert main(["campaign", "--controller", "piecewise", "--sizes", "1", "--all", "--duration", "110",
                 "--announce-failures", "--jobs", "1", "--out", str(tmp_path / "c"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    e = rep["by_size"]["1"]
    assert (e["combinations"], e["classes"], e["refused"], e["errors"]) == (12, 1, 0, 0)
    assert e["basis"]["measured"] == 12 and e["simulated_runs"] == 24
    assert e["handled"]["both"] == {"combinations": 12, "combinations_pct": 100.0, "classes": 1,
                                    "classes_pct": 100.0}
