"""report.md: every section, assembled."""

import re

from tests.experiments.report.rows import edit, failed, paper_like
from vpi_marl.experiments.config import ExperimentConfig
from vpi_marl.experiments.report import write_report
from vpi_marl.experiments.report.comparison import Run
from vpi_marl.kinds import DEFAULT_LAYERS

SECTIONS = [
    "## Configuration",
    "## Totals",
    "## Per condition",
    "## Per condition, whole grid",
    "## The paper's findings",
    "## Layer metrics",
    "## Figures",
]


def _table_widths(text):
    widths = set()
    for line in text.splitlines():
        if line.startswith("|"):
            widths.add(len(re.findall(r"(?<!\\)\|", line)))
    return widths


def _headings(text):
    return [line for line in text.splitlines() if line.startswith("## ")]


def test_report_has_every_section_in_order(tmp_path):
    figures_dir = tmp_path / "figures"
    figures_dir.mkdir()
    figure = figures_dir / "quantitative_dfront_21.5.png"
    figure.write_bytes(b"\x89PNG\r\n\x1a\n")
    rows = [*paper_like(), failed("oac", 21.5, 4.0, 9)]
    config = ExperimentConfig(episodes=4).resolved().as_dict()
    config["wall_time_s"] = 12.5
    path = write_report(rows, config, tmp_path, [figure], figure_errors=["mpc: RuntimeError: x"])
    assert path == tmp_path / "report.md"
    text = path.read_text()
    assert _headings(text) == SECTIONS
    assert '| `preset` | "paper" |' in text
    assert "`conditions`" not in text  # shown as the table of layers instead
    assert "### Conditions" in text
    assert (
        "| VKC | time_gap | social_force | point_mass | constant_velocity | vkc | longitudinal |"
        in text
    )
    assert "Episodes stored: 49 (48 completed, 1 failed)" in text
    assert "RuntimeError: plugin exploded" in text
    assert "Wall time: 12.5 s" in text
    assert "| 21.5 | 10 | VKC | 4 | 0 | 25% | 50% | 25% |" in text
    assert "| 21.5 | 4 | OAC | 5 | 1 | 0% |" in text
    assert text.count("- Verdict: **supported**") == 5
    assert "Played by" not in text and "### Group" not in text  # one group: as the paper
    assert "[quantitative_dfront_21.5.png](figures/quantitative_dfront_21.5.png)" in text
    assert "![quantitative_dfront_21.5](figures/quantitative_dfront_21.5.png)" in text
    assert "### Figures that could not be drawn\n\n- mpc: RuntimeError: x" in text
    assert not re.search(r"<[a-zA-Z/!]", text)  # markdown only, no HTML
    assert _table_widths(text) == {3, 8, 9, 19}  # settings, layers, whole grid, per cell
    assert re.search(r"^\| VKC \| \d+ \| \d+% \|", text, flags=re.MULTILINE)


def test_report_marks_unsupported_and_undecided_findings(tmp_path):
    rows = edit(paper_like(), lambda r: r["condition"] == "mpc", max_abs_accel=6.5)
    rows = [r for r in rows if r["condition"] != "vkc"]
    text = write_report(rows, {}, tmp_path, []).read_text()
    assert "- Verdict: **not supported**" in text
    assert "- Verdict: **not enough data**" in text
    assert "No configuration was recorded." in text
    assert "### Conditions" not in text
    assert "quantitative_dfront_21.5.png (not generated)" in text
    assert "Wall time" not in text


def test_a_010_configuration_shows_its_conditions_layers(tmp_path):
    config = {"version": "0.1.0", "preset": "paper", "controllers": ["vkc", "oac", "mpc"],
              "predictor": "kalman"}  # fmt: skip
    text = write_report(paper_like(), config, tmp_path, []).read_text()
    assert "Written by vpi_marl 0.1.0" in text
    assert "| MPC | time_gap | social_force | point_mass | kalman | mpc | longitudinal |" in text
    assert text.count("- Verdict: **supported**") == 5


def test_a_run_of_two_groups_checks_the_findings_in_each(tmp_path):
    names = {"vkc": "vkc-k", "oac": "oac-k", "mpc": "mpc-k"}
    kalman = {"type": "kalman", "sigma_a": 0.5}
    config = {
        "preset": "paper",
        "conditions": {
            **{c: {**DEFAULT_LAYERS, "vehicle": c} for c in ("vkc", "oac", "mpc")},
            **{n: {**DEFAULT_LAYERS, "vehicle": c, "predictor": kalman} for c, n in names.items()},
            "other": {**DEFAULT_LAYERS, "vehicle": "zzz"},
        },
    }
    rows = (
        paper_like()
        + paper_like(names=names)
        + paper_like(controllers=("vkc",), names={"vkc": "other"})
    )
    text = write_report(rows, config, tmp_path, []).read_text()
    assert "The conditions form 2 groups" in text
    assert "### Group 1: VKC = vkc, OAC = oac, MPC = mpc (predictor constant_velocity)" in text
    assert (
        "### Group 2: VKC = vkc-k, OAC = oac-k, MPC = mpc-k (predictor kalman(sigma_a=0.5))" in text
    )
    assert "Not in any group checked: other (no vehicle layer" in text
    assert text.count("- Verdict: **supported**") == 10
    assert "#### 5. When the pedestrian yields" in text


def test_a_run_without_the_papers_controllers_checks_no_findings(tmp_path):
    rows = paper_like(controllers=("vkc",), names={"vkc": "zzz"})
    text = write_report(rows, {"conditions": {"zzz": {"vehicle": "zzz"}}}, tmp_path, []).read_text()
    assert "No condition plays VKC, OAC or MPC" in text


def test_renamed_conditions_say_who_plays_the_controllers(tmp_path):
    names = {"vkc": "a", "oac": "b", "mpc": "c"}
    config = {"conditions": {n: {**DEFAULT_LAYERS, "vehicle": c} for c, n in names.items()}}
    text = write_report(paper_like(names=names), config, tmp_path, []).read_text()
    assert "Played by: VKC = a, OAC = b, MPC = c." in text
    assert text.count("- Verdict: **supported**") == 5


def test_the_comparison_sets_both_runs_verdicts_side_by_side(tmp_path):
    rough = edit(paper_like(), lambda r: r["condition"] == "mpc", max_abs_accel=6.5)
    other = Run("OTHER (reference)", {"preset": "reference"}, rough)
    text = write_report(paper_like(), {"preset": "paper"}, tmp_path, [], compare=other).read_text()
    assert _headings(text)[-1] == "## Compared with OTHER (reference)"
    assert "| finding | this run (paper) | OTHER (reference) |  |" in text
    smoother = "| MPC is smoother than OAC (lower max \\|a\\|). |"
    assert f"{smoother} supported | not supported | **disagree** |" in text
    assert text.count("**disagree**") == 1
