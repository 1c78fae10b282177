"""bench/results.py names the command that regenerates its report, and links the docs from
wherever the report is written."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]


def _results() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_results", ROOT / "bench" / "results.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_the_defaults_are_make_results_and_anything_else_is_spelled_out() -> None:
    results = _results()
    p = results.parser()
    assert results.regenerate_command(p.parse_args([])) == "make results"
    quick = p.parse_args(["--paper-episodes", "200", "--work", str(ROOT / "runs" / "results-quick"),
                          "--docs", str(ROOT / "runs" / "results-quick" / "report")])
    assert results.regenerate_command(quick) == "make results-quick"
    almost = p.parse_args(["--paper-episodes", "150", "--work", str(ROOT / "runs" / "results-quick"),
                           "--docs", str(ROOT / "runs" / "results-quick" / "report")])
    assert results.regenerate_command(almost) == (
        ".venv/bin/python bench/results.py --work runs/results-quick --docs runs/results-quick/report "
        "--paper-episodes 150")
    make = (ROOT / "Makefile").read_text()
    assert ("bench/results.py --paper-episodes 200 --work runs/results-quick --docs runs/results-quick/report"
            in make)
    workers = (os.cpu_count() or 1) + 1
    other = p.parse_args(["--seeds", "3", "--workers", str(workers), "--docs", "/elsewhere"])
    assert results.regenerate_command(other) == (
        f".venv/bin/python bench/results.py --docs /elsewhere --seeds 3 --workers {workers}")


def test_the_report_links_the_docs_from_where_it_is_written() -> None:
    results = _results()
    row = {"env": "paper-env1", "moving": 0, "method": "idqn", "paper": None, "vs_paper": None,
           "success_pct": {"iqm": 50.0, "ci95": [40.0, 60.0]}}
    report = {"table6": [row], "table7": [row]}
    cost = {"runs": 1, "span_s": 60.0, "run_s": 60.0}
    for docs, link in ((ROOT / "docs" / "results", ".."), (ROOT / "runs" / "q" / "report", "../../../docs")):
        meta = {"command": "make results", "commit": "abc", "date": "2026-12-17", "machine": "m",
                "workers": "2", "cores": "2", "docs": os.path.relpath(ROOT / "docs", docs)}
        md = results.summary_md({"paper": report, "ours": report}, {"paper": cost, "ours": cost}, meta, 0.0)
        assert f"]({link}/training.md#profiles)" in md
        assert "with 2 workers on 2 cores" in md
        assert (docs / link / "training.md").resolve() == ROOT / "docs" / "training.md"
