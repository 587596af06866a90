"""LeWM-style CEM proposer (the planners ablation's MPC row): it minimises the caller's cost over
H-step chunks inside the action bounds, warm-starts from its previous plan, and hands the
Social-WM policy its k cheapest chunks."""
import pytest
import torch
from test_wm import HIGH, LOW

from socialwm.planner.cem import CEMProposer
from socialwm.planner.config import CEMConfig
from socialwm.wm.model import ActionNormalizer

H = 4
CFG = CEMConfig(samples=128, iterations=12, elites=16, init_std=1.0, min_std=0.01, seed=0)
CTX = torch.zeros(3, 4, 16), torch.zeros(2, 3)                    # z_hist (Tc, M, D), a_hist (Tc-1, 3): unused by CEM
NORM = ActionNormalizer(LOW, HIGH)
LOW_T, HIGH_T = NORM.low, NORM.high


def quadratic(target_phys: torch.Tensor):
    """Cost = squared distance to a target chunk in normalised units; records every batch scored."""
    seen = []

    def score(chunks):
        seen.append(chunks.clone())
        return (NORM.normalize(chunks) - NORM.normalize(target_phys)).square().sum(dim=(1, 2))

    return score, seen


def test_cem_finds_the_minimum_of_a_quadratic_cost_and_returns_the_k_cheapest_sorted():
    target = NORM.denormalize(torch.tensor([[0.6, -0.3, 0.1], [0.5, 0.0, -0.4], [0.2, 0.4, 0.0], [-0.5, 0.1, 0.7]]))
    score, seen = quadratic(target)
    cem = CEMProposer(CFG, H, LOW, HIGH)
    out = cem.propose(*CTX, k=8, score_fn=score)
    assert out.shape == (8, H, 3)
    assert (NORM.normalize(out[0]) - NORM.normalize(target)).abs().max() < 0.05
    costs = score(out)
    assert torch.all(costs[1:] >= costs[:-1]) and torch.allclose(costs, cem.last_costs)
    # one batch per iteration
    assert len(seen) == CFG.iterations + 1 and all(s.shape == (CFG.samples, H, 3) for s in seen[:-1])


def test_every_scored_and_returned_chunk_stays_inside_the_action_bounds():
    target = NORM.denormalize(torch.full((H, 3), 1.8))            # the optimum lies outside the bounds
    score, seen = quadratic(target)
    out = CEMProposer(CFG, H, LOW, HIGH).propose(*CTX, k=4, score_fn=score)
    for chunks in seen:
        assert bool((chunks >= LOW_T - 1e-6).all() and (chunks <= HIGH_T + 1e-6).all())
    assert (NORM.normalize(out[0]) - 1.0).abs().max() < 0.05        # it presses against the upper bound


def test_the_next_step_starts_from_the_previous_plan_shifted_by_one_step_and_reset_forgets_it():
    target = NORM.denormalize(torch.linspace(-0.8, 0.8, H * 3).view(H, 3))
    score, seen = quadratic(target)
    cem = CEMProposer(CFG, H, LOW, HIGH)
    cem.propose(*CTX, k=2, score_fn=score)
    plan = cem.plan_norm.clone()
    assert (plan - NORM.normalize(target)).abs().max() < 0.05
    seen.clear()
    cem.propose(*CTX, k=2, score_fn=score)
    first = NORM.normalize(seen[0][0])                              # sample 0 of the first iteration = the initial mean
    assert torch.allclose(first[:-1], plan[1:], atol=1e-5) and torch.allclose(first[-1], torch.zeros(3), atol=1e-5)
    cem.reset(seed=1)
    seen.clear()
    cem.propose(*CTX, k=2, score_fn=score)
    assert torch.allclose(NORM.normalize(seen[0][0]), torch.zeros(H, 3), atol=1e-5)
    cold = CEMProposer(CEMConfig(samples=16, iterations=2, elites=4, warm_start=False), H, LOW, HIGH)
    cold.propose(*CTX, k=1, score_fn=score)
    assert torch.equal(cold.initial_mean(), torch.zeros(H, 3))


def test_same_seed_same_plan_and_reset_reseeds():
    score, _ = quadratic(NORM.denormalize(torch.zeros(H, 3)))
    noisy = lambda c: score(c) + 0.0 * c.sum(dim=(1, 2))
    a = CEMProposer(CFG, H, LOW, HIGH).propose(*CTX, k=3, score_fn=noisy)
    b = CEMProposer(CFG, H, LOW, HIGH).propose(*CTX, k=3, score_fn=noisy)
    assert torch.equal(a, b)
    cem = CEMProposer(CFG, H, LOW, HIGH)
    cem.reset(seed=7)
    c = cem.propose(*CTX, k=3, score_fn=noisy)
    cem.reset(seed=7)
    assert torch.equal(c, cem.propose(*CTX, k=3, score_fn=noisy))
    torch.manual_seed(5)                                            # no seed: drawn from torch's (per-episode) RNG
    cem.reset()
    d = cem.propose(*CTX, k=3, score_fn=noisy)
    torch.manual_seed(5)
    cem.reset()
    assert torch.equal(d, cem.propose(*CTX, k=3, score_fn=noisy))


def test_nan_costs_lose_and_a_wrong_cost_shape_or_config_fails_clearly():
    target = NORM.denormalize(torch.zeros(H, 3))
    score, _ = quadratic(target)
    with_nan = lambda c: torch.where(NORM.normalize(c)[:, 0, 0] > 0.5, torch.tensor(float("nan")), score(c))
    out = CEMProposer(CFG, H, LOW, HIGH).propose(*CTX, k=4, score_fn=with_nan)
    assert bool((NORM.normalize(out)[:, 0, 0] <= 0.5).all())
    with pytest.raises(ValueError, match="score_fn"):
        CEMProposer(CFG, H, LOW, HIGH).propose(*CTX, k=4, score_fn=lambda c: score(c)[:3])
    with pytest.raises(ValueError, match="k=200"):
        CEMProposer(CFG, H, LOW, HIGH).propose(*CTX, k=200, score_fn=score)
    with pytest.raises(ValueError, match="elites"):
        CEMConfig(samples=10, elites=11)
    with pytest.raises(ValueError, match="samples"):
        CEMConfig(samples=1, elites=1)
    with pytest.raises(ValueError, match="min_std"):
        CEMConfig(init_std=0.1, min_std=0.5)


def test_every_proposer_shares_the_planners_interface():
    import inspect

    from socialwm.planner.social_wm import PROPOSERS, Proposer

    assert set(PROPOSERS) == {"cvae", "cem", "diffusion"}
    from socialwm.cvae.model import CVAEProposer
    from socialwm.diffusion.model import DiffusionProposer

    for cls in (CEMProposer, CVAEProposer, DiffusionProposer):
        for method in ("reset", "propose"):
            params = inspect.signature(getattr(cls, method)).parameters
            wanted = inspect.signature(getattr(Proposer, method)).parameters
            assert list(params)[:len(wanted)] == list(wanted), (cls, method)
    cem = CEMProposer(CFG, H, LOW, HIGH)
    cem.reset()
    score, seen = quadratic(torch.zeros(H, 3))
    cem.propose(*CTX, 4, score)
    assert len(seen) == CFG.iterations                       # CEM optimises the score it is handed
