from pathlib import Path

import pytest

from twrctl.analysis.parallel import single_blas_thread

single_blas_thread()  # as the CLI and its workers run: two xdist workers share 2 cores

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


@pytest.fixture
def scenarios_dir() -> Path:
    return SCENARIOS


def pytest_terminal_summary(terminalreporter):
    """Show which committed cells the rotating reproduce sample recomputed
    (tests/test_reproduce_sample.py; the property travels from an xdist worker)."""
    for rep in terminalreporter.stats.get("passed", []) + terminalreporter.stats.get(
            "failed", []):
        for name, text in getattr(rep, "user_properties", []):
            if name == "reproduce_sample" and rep.when == "call":
                terminalreporter.write_sep("-", "reproduce sample")
                terminalreporter.write_line(text)
