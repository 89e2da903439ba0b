from pathlib import Path

import pytest

from twrctl.analysis.parallel import single_blas_thread

single_blas_thread()  # as the CLI and its workers run: two xdist workers share 2 cores

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


@pytest.fixture
def scenarios_dir() -> Path:
    return SCENARIOS
