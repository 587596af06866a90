"""Stage 07's image-goal diagnostics on the session's test-profile chain (tests/conftest.py): diagnostics.json
agrees with the metrics files and its own params, and the reports carry its section."""
import json

import pytest

from socialwm.config import load_params
from socialwm.eval.goals import IMAGE_GOALS
from socialwm.report.image_diag import TITLE


@pytest.fixture(scope="module")
def tree(chain):
    tmp, _, _ = chain
    return tmp / "artifacts" / "test", tmp / "reports" / "test"


def test_diagnostics_agree_with_the_metrics_and_the_params(tree):
    a, _ = tree
    ev = load_params("params.yaml", "test")["eval"]
    diag = json.loads((a / "eval_image" / "diagnostics.json").read_text())
    for goal in IMAGE_GOALS:
        metrics = json.loads((a / "eval" / goal / "social_wm" / "metrics.json").read_text())
        approach = diag["approach"][goal]["social_wm"]
        assert approach["episodes"] == metrics["episodes"]
        assert approach["SR"] == metrics["SR"] and approach["ci95"]["SR"] == metrics["ci95"]["SR"]
        assert approach["SR"] <= approach["SR@0.5"] <= approach["SR@1.0"]
        assert len(approach["progress_curve"]) == load_params("params.yaml", "test")["sim"].episode.max_steps + 1
        rank = diag["ranking"][goal]
        assert rank["states"] == ev.diag_states and rank["replay_max_deviation_m"] < 1e-6
        assert all(len(s["imagined"]) == len(s["rendered"]) == rank["K"] for s in rank["per_state"])
        assert 0.0 <= rank["imagined_vs_oracle"]["top1"] <= 1.0
    assert diag["approach"]["image_subgoal"]["social_wm"]["subgoal_index_mismatch_steps"] == 0
    land = diag["landscape"]
    assert len(land["nodes"]) == ev.diag_landscape_episodes * (ev.diag_landscape_nodes + 1)
    assert set(land["summary"]) == set(ev.diag_spaces)
    assert all(set(per) == set(ev.diag_costs) for per in land["summary"].values())


def test_the_image_reports_carry_the_diagnostics(tree):
    _, r = tree
    for goal in IMAGE_GOALS:
        text = (r / f"eval_{goal}.md").read_text()
        assert text.count(TITLE) == 1 and "SR@0.5 %" in text and "Err@Min" in text
        assert (r / "figures" / f"eval_{goal}_progress.png").stat().st_size > 0
    assert "### Image goals: diagnostics" in (r / "README.md").read_text()
