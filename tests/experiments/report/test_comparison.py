"""The comparison of two runs' findings, group by group."""

from tests.experiments.report.rows import edit, paper_like
from vpi_marl.experiments.report import comparison
from vpi_marl.experiments.report.comparison import Run
from vpi_marl.kinds import DEFAULT_LAYERS

KALMAN = {"type": "kalman", "sigma_a": 0.5}
NAMES = {"vkc": "vkc-k", "oac": "oac-k", "mpc": "mpc-k"}


def _two_groups(rows):
    conditions = {c: {**DEFAULT_LAYERS, "vehicle": c} for c in ("vkc", "oac", "mpc")}
    conditions |= {
        n: {**DEFAULT_LAYERS, "vehicle": c, "predictor": KALMAN} for c, n in NAMES.items()
    }
    return {"conditions": conditions}, rows


def test_groups_are_matched_by_the_conditions_that_play_the_controllers():
    mine = Run("mine", *_two_groups(paper_like() + paper_like(names=NAMES)))
    rough = edit(paper_like(names=NAMES), lambda r: r["condition"] == "mpc-k", max_abs_accel=9.0)
    theirs = Run("theirs", *_two_groups(paper_like() + rough))
    text = "\n".join(comparison.section(mine, theirs))
    assert "### VKC = vkc, OAC = oac, MPC = mpc / VKC = vkc, OAC = oac, MPC = mpc" in text
    assert "### VKC = vkc-k, OAC = oac-k, MPC = mpc-k /" in text
    assert text.count("**disagree**") == 1
    one = Run("one", {}, paper_like())  # a run of the plain group only
    text = "\n".join(comparison.section(mine, one))
    assert "- VKC = vkc-k, OAC = oac-k, MPC = mpc-k: no group of the same conditions in one" in text
    assert text.count("| supported | supported |") == 5


def test_runs_of_one_group_each_are_compared_whatever_the_names():
    mine = Run("mine", {}, paper_like())
    theirs = Run("theirs", {}, paper_like(names={"vkc": "VKC"}))
    text = "\n".join(comparison.section(mine, theirs))
    assert "### VKC = vkc, OAC = oac, MPC = mpc / VKC = VKC, OAC = oac, MPC = mpc" in text
    assert text.count("| supported | supported |") == 5
    nothing = Run("nothing", {}, paper_like(controllers=("vkc",), names={"vkc": "zzz"}))
    assert "One of the runs has no condition playing" in "\n".join(
        comparison.section(mine, nothing)
    )
