"""The chunked study runner: resume after an interruption gives the same report as an
uninterrupted run, a torn line is dropped, and 4 devices (sharded, in a subprocess with
XLA_FLAGS=--xla_force_host_platform_device_count=4) or 2 worker processes give the same
chunk records and report as 1 device in 1 process."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tubejax.study import StudyConfig, deterministic, run_study
from tubejax.study._report import REPORT_FILE
from tubejax.study._resume import CHUNKS_FILE

ROOT = Path(__file__).resolve().parent.parent
CONFIG = dict(cases=4 * 512, chunk=512, distributions=("axial",), verify=2, confirm=4, kernel_check=False, examples=1)


def strip_wall(path):
    return [{k: v for k, v in json.loads(line).items() if k != "wall_s"} for line in Path(path).read_text().splitlines()]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("study_a")
    return out, run_study(StudyConfig(**CONFIG), out, progress=False)


def test_report_content(uninterrupted):
    out, rep = uninterrupted
    assert rep["chunks_done"] == rep["chunks_total"] == 4 and rep["cases"] == 4 * 512
    assert set(rep["per_distribution"]) == {"axial"}
    for name in ("a_third_derivative_at_most_1_root", "b_first_derivative_at_most_3_roots", "c_middle_of_three_is_maximum"):
        assert name in rep["claims"]
    total = rep["total"]
    n_intervals = sum(sum(total["hist"][k]["front1"]) for k in total["hist"])
    assert n_intervals == sum(i * c for i, c in enumerate(total["intervals_per_case"]))
    assert rep["checker"]["verify_mismatches"] == 0
    assert rep["checker"]["violations_confirmed"] == rep["checker"]["violations_recounted"]
    assert json.loads((out / REPORT_FILE).read_text())["cases"] == rep["cases"]


def test_resume_after_interruption_gives_the_same_report(uninterrupted, tmp_path):
    _, full = uninterrupted
    config = StudyConfig(**CONFIG)
    part = run_study(config, tmp_path, progress=False, max_chunks=2)
    assert part["chunks_done"] == 2
    with open(tmp_path / CHUNKS_FILE, "a") as fh:  # a chunk torn by the interruption
        fh.write('{"chunk": 2, "distribution": "axial", "tal')
    resumed = run_study(config, tmp_path, progress=False)
    assert deterministic(resumed) == deterministic(full)
    assert len((tmp_path / CHUNKS_FILE).read_text().splitlines()) == 4


def test_other_configuration_is_refused(uninterrupted):
    out, _ = uninterrupted
    with pytest.raises(ValueError, match="another configuration"):
        run_study(StudyConfig(**(CONFIG | {"seed": 1})), out, progress=False)


def test_bad_configuration():
    with pytest.raises(ValueError, match="unknown distribution"):
        StudyConfig(distributions=("nope",))
    with pytest.raises(ValueError, match="positive"):
        StudyConfig(cases=0)


def test_bad_worker_count(tmp_path):
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        run_study(StudyConfig(**CONFIG), tmp_path, progress=False, workers=0)


def test_two_worker_processes_give_the_same_records(uninterrupted, tmp_path):
    a, full = uninterrupted
    parallel = run_study(StudyConfig(**CONFIG), tmp_path, progress=False, workers=2)
    assert deterministic(parallel) == json.loads(json.dumps(deterministic(full)))
    assert strip_wall(tmp_path / CHUNKS_FILE) == strip_wall(a / CHUNKS_FILE)


def test_sharded_over_four_devices_gives_the_same_report(uninterrupted, tmp_path):
    a, full = uninterrupted
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        import jax
        jax.config.update("jax_enable_x64", True)
        assert jax.device_count() == 4, jax.devices()
        from tubejax.study import StudyConfig, run_study
        run_study(StudyConfig(**{CONFIG!r}), {str(tmp_path)!r}, progress=False)
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    subprocess.run([sys.executable, "-c", script], env=env, check=True, timeout=900)
    sharded = json.loads((tmp_path / REPORT_FILE).read_text())
    assert deterministic(sharded) == json.loads(json.dumps(deterministic(full)))
    assert strip_wall(tmp_path / CHUNKS_FILE) == strip_wall(a / CHUNKS_FILE)
