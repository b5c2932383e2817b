"""What a result depends on is recorded: the machine and the kernel settings, in summary.json."""

import json
from pathlib import Path

from dronenav_mj.numerics import environment
from dronenav_mj.train import RunConfig, train_run

TINY = "....G\n.#.#.\n.#...\n...#.\nS....\n"


def test_summary_records_the_cpu_and_the_kernels(tmp_path: Path):
    (tmp_path / "tiny.txt").write_text(TINY)
    cfg = RunConfig(algo="dqn", map=str(tmp_path / "tiny.txt"), episodes=3, seed=0)
    train_run(cfg, tmp_path / "run", progress=False)
    record = json.loads((tmp_path / "run" / "summary.json").read_text())["cpu"]
    assert record == json.loads(json.dumps(environment()))
    assert record["vendor"] and record["model"]
    assert record["torch_cpu_capability"] in ("DEFAULT", "AVX2", "AVX512")
    assert record["mkl"] and record["mkl_cbwr_branch"]
    assert isinstance(record["settings"], dict) and isinstance(record["pinned"], bool)
