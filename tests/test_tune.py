"""kafsim tune (issue 25, docs/identification.md): a reduced tune of the theta gains over two subjects.

paper-sim with one cycle and subjects 1 and 3, budget 17 candidates (the scenario's own gains and two
generations of 8), on 2 workers. The full claim (three subjects, three cycles) is the pinned block of
docs/identification.md.
"""

from __future__ import annotations

import tomllib

import pytest

from tests.cli_helpers import REPO, assert_clean_input_error, kafsim

pytestmark = [pytest.mark.slow, pytest.mark.integration]

VARY = ["--vary", "controller.kp_theta=60:480", "--vary", "controller.ki_theta=0:240"]
#: the theta motor's peak current with the paper's gains is 5.8 A (subject 1) and 8.1 A (subject 3);
#: the unconstrained optimum of this box draws 9.5 A for subject 3
CURRENT_BOUND_A = 8.5


def _scenario(tmp_path, extra: str = "") -> str:
    text = (REPO / "scenarios" / "paper-sim.toml").read_text()
    text = text.replace("n_cycles = 3", "n_cycles = 1").replace("subject = [1, 2, 3]", "subject = [1, 3]")
    p = tmp_path / "short.toml"
    p.write_text(text + extra)
    return str(p)


def _cases(data):
    return {c["label"]: c for c in data["tune"]["cases"]}


@pytest.fixture(scope="module")
def unconstrained(tmp_path_factory):
    d = tmp_path_factory.mktemp("tune")
    out = d / "gains.toml"
    proc = kafsim("tune", _scenario(d), *VARY, "--minimize", "rms_deg.theta", "--budget", "17", "--out", out,
                  "--report", d / "report", "--jobs", "2", timeout=900)
    return proc, out, d


def test_tune_lowers_the_worst_case_with_every_expectation_holding(unconstrained):
    proc, out, d = unconstrained
    assert proc.returncode == 0, proc.stderr
    assert "generation 1:" in proc.stderr                      # progress while it runs
    data = tomllib.loads(out.read_text())
    kp, ki = data["controller"]["kp_theta"], data["controller"]["ki_theta"]
    assert out.read_text().splitlines()[2].endswith(f"--set controller.kp_theta={kp!r} --set controller.ki_theta={ki!r}")
    assert 60 <= kp <= 480 and 0 <= ki <= 240
    t = data["tune"]
    assert t["feasible"] and t["candidates"] == 17 and t["sessions"] == 34
    cases = _cases(data)
    assert set(cases) == {"subject=1", "subject=3"}
    assert all(c["tuned_passed"] and c["paper_passed"] for c in cases.values())
    # the objective is the worst case, at the paper's gains and at the tuned ones
    assert t["objective_paper"] == max(c["paper"] for c in cases.values())
    assert t["objective_tuned"] == max(c["tuned"] for c in cases.values())
    assert t["objective_tuned"] < 0.8 * t["objective_paper"]
    for f in ("convergence.png", "population.png"):
        assert (d / "report" / f).stat().st_size > 10_000


def test_tune_is_reproducible_with_its_seed(unconstrained, tmp_path):
    """The same seed gives the same gains in this process (in-process runner) as on the pool."""
    from kafsim.orchestrator.scenario import load_scenario
    from kafsim.twin.tune import parse_vary, tune
    _, out, d = unconstrained
    sc = load_scenario(_scenario(tmp_path))
    r = tune(sc, parse_vary(VARY[1::2], sc), "rms_deg.theta", budget=17, seed=0, jobs=1)
    data = tomllib.loads(out.read_text())
    assert [float(v) for v in r.best_x] == [data["controller"]["kp_theta"], data["controller"]["ki_theta"]]


def test_every_expectation_constrains_the_search(unconstrained, tmp_path):
    """With a bound on the theta current that the unconstrained optimum breaks, the tuned gains keep it in
    every case (and still beat the paper's gains)."""
    _, out0, _ = unconstrained
    extra = f'\n[[expect]]\nmetric = "peak_current_a.theta"\nlt = {CURRENT_BOUND_A}\n'
    out = tmp_path / "gains.toml"
    proc = kafsim("tune", _scenario(tmp_path, extra), *VARY, "--minimize", "rms_deg.theta", "--budget", "17",
                  "--out", out, "--jobs", "2", "--quiet", timeout=900)
    assert proc.returncode == 0, proc.stderr
    data = tomllib.loads(out.read_text())
    assert data["tune"]["feasible"]
    assert all(c["tuned_passed"] for c in _cases(data).values())
    assert (data["controller"]["kp_theta"], data["controller"]["ki_theta"]) != \
        (tomllib.loads(out0.read_text())["controller"]["kp_theta"], tomllib.loads(out0.read_text())["controller"]["ki_theta"])
    assert data["tune"]["objective_tuned"] < data["tune"]["objective_paper"]


def test_errors_are_clear(tmp_path):
    sc = _scenario(tmp_path)
    out = tmp_path / "g.toml"
    for vary, words in (("controller.kp_theta", ["--vary", "KEY=LO:HI"]),
                        ("controller.kp_theta=300:60", ["--vary", "LO < HI"]),
                        ("controller.kp_thetaa=1:2", ["--vary", "kp_thetaa"]),
                        ("controller.kp_theta=-5:2", ["--vary", "-5"])):
        assert_clean_input_error(kafsim("tune", sc, "--vary", vary, "--minimize", "rms_deg.theta", "--out", out),
                                 *words)
    assert_clean_input_error(kafsim("tune", sc, *VARY, "--minimize", "rms_deg.thetaa", "--out", out),
                             "--minimize", "rms_deg.thetaa")
    assert_clean_input_error(kafsim("tune", sc, *VARY, "--minimize", "rms_deg.theta", "--budget", "5", "--out", out),
                             "--budget", "17")
    assert not out.exists()
