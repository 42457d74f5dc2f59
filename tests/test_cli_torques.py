"""Issue 2: ``kafsim torques`` end to end."""

from __future__ import annotations

import csv

import pytest

from tests.cli_helpers import assert_clean_input_error, kafsim


def test_torques_writes_csv_table_and_plot(tmp_path):
    out, png = tmp_path / "torques.csv", tmp_path / "torques.png"
    proc = kafsim("torques", "--subject", 2, "--trajectory", "sine", "--rate", 100, "--out", out, "--plot", png)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["t_s", "theta_deg", "phi_deg", "alpha_deg", "psi_deg", "T_theta_Nm", "T_phi_Nm", "T_alpha_Nm",
                       "T_psi_Nm"]                     # issue 22: each column names its unit
    assert len(rows) == 1 + 1501                       # one 15 s period at 100 Hz, both ends
    first, last = rows[1], rows[-1]
    assert float(first[0]) == 0.0 and float(last[0]) == pytest.approx(15.0)
    assert float(first[2]) == pytest.approx(15.0)       # phi = 15 cos(0) deg
    assert float(rows[751][1]) == pytest.approx(90.0)   # theta = 45 (1 - cos(pi)) deg at 7.5 s
    peak = max(abs(float(r[5])) for r in rows[1:])
    assert peak == pytest.approx(29.0, rel=0.03)
    assert "T_theta" in proc.stdout and f"{peak:.2f}" in proc.stdout
    theta = next(ln for ln in proc.stdout.splitlines() if "T_theta" in ln)
    assert f"{100 * (peak / 29.0 - 1):+.1f}%" in theta      # subject 2 is the paper's (Table 1) subject
    assert png.stat().st_size > 10000 and png.read_bytes()[:4] == b"\x89PNG"


def test_param_file_overrides_stiffness(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text("k_theta = 0.0\n[stiffness_scale]\nphi = 2.0\n")
    out = tmp_path / "t.csv"
    proc = kafsim("torques", "--params", params, "--out", out)
    assert proc.returncode == 0, proc.stderr
    peak = max(abs(float(r.split(",")[5])) for r in out.read_text().splitlines()[1:])
    # without the knee spring (3.58 N m/rad x pi/2 rad = 5.6 N m) the peak drops accordingly
    assert peak == pytest.approx(29.34 - 3.58 * 3.14159 / 2, abs=0.3)


@pytest.mark.parametrize("args,words", [
    (["--subject", "7"], ["subject", "7", "1, 2, 3"]),
    (["--mass", "0"], ["mass", "0", "> 0"]),
    (["--mass", "-5"], ["mass", "-5"]),
    (["--height", "-1"], ["height", "-1"]),
    (["--height", "nan"], ["height", "nan", "finite"]),
    (["--mass", "nan"], ["mass", "nan"]),
    (["--height", "2.5"], ["height", "2.5", "1.9"]),
    (["--rate", "0"], ["rate", "0"]),
    (["--params", "/no/such/file.toml"], ["params", "/no/such/file.toml"]),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, words):
    out = tmp_path / "t.csv"
    proc = kafsim("torques", *args, "--out", out)
    assert_clean_input_error(proc, *words)
    assert not out.exists()                           # nothing half-written
    assert list(tmp_path.iterdir()) == []


def test_bad_param_file_names_the_key(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text("[motor.theta]\nR = -2\n")
    assert_clean_input_error(kafsim("torques", "--params", params), "motor.theta.R", "-2")
    params.write_text("[motor.theta]\nRR = 1\n")
    assert_clean_input_error(kafsim("torques", "--params", params), "motor.theta.RR", "unknown")
    params.write_text("this is = not toml [")
    assert_clean_input_error(kafsim("torques", "--params", params), "params", "TOML")


@pytest.mark.parametrize("args,who", [
    (["--subject", "3"], "subject 3 (85 kg, 1.9 m)"),
    (["--subject", "1"], "subject 1 (45 kg, 1.5 m)"),
    (["--subject", "2", "--mass", "80"], "subject 2 with 80 kg, 1.7 m"),
])
def test_paper_figure_is_compared_only_for_the_table_1_subject(args, who):
    """Issue 22: the paper's 29 N m is the Table 1 subject's (65 kg, 1.7 m; sec. 4.1 / Figure 9):
    any other subject shows no percentage, and says why."""
    proc = kafsim("torques", *args)
    assert proc.returncode == 0, proc.stderr
    text = " ".join(proc.stdout.split())
    assert f"Peak joint torques, eq. 17 trajectory, {who}" in text
    theta = next(ln for ln in proc.stdout.splitlines() if "T_theta" in ln)
    assert "%" not in proc.stdout and " 29 " not in theta
    assert "Table 1 subject" in theta
    phi = next(ln for ln in proc.stdout.splitlines() if "T_phi" in ln)
    assert "the paper gives no figure" in phi


@pytest.mark.parametrize("subject,paper_line", [(3, False), (2, True)])
def test_torque_plot_title_names_the_subject(subject, paper_line, tmp_path, monkeypatch, capsys):
    """kafsim torques --plot: the figure it draws (caught in place of the PNG) names the subject and
    draws the paper's line only for the paper's subject."""
    from matplotlib.figure import Figure
    from kafsim.cli import main
    from kafsim.cli.commands import torques
    figs = []

    def keep(path, draw, **kw):
        fig = Figure()
        draw(fig)
        figs.append(fig)
    monkeypatch.setattr(torques, "save_figure", keep)
    assert main(["torques", "--subject", str(subject), "--rate", "20", "--plot", str(tmp_path / "p.png")]) == 0
    m, h = {2: (65, 1.7), 3: (85, 1.9)}[subject]
    assert f"subject {subject} ({m} kg, {h} m)" in figs[0]._suptitle.get_text()
    labels = [ln.get_label() for ax in figs[0].axes for ln in ax.get_lines()]
    assert ("paper: about 29 N m" in labels) == paper_line
