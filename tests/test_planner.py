"""The propose-imagine-evaluate-select planner on constructed cases (paper section 3.6)."""
import numpy as np
import pytest
import torch

from socialwm.eval.policy import EpisodeContext
from socialwm.kinematics import integrate_chunk
from socialwm.planner.select import choose, image_cost, position_cost
from socialwm.planner.social_wm import SocialWMPolicy

H, M, D = 4, 1, 3
PED_CAP_M = 0.06        # the constructed pedestrian lets the robot advance at most this per step


class LineWorld:
    """A fake world model on a line: latent[0] = distance travelled; a pedestrian ahead caps the
    realized forward motion at PED_CAP_M per step, and the 'inverse dynamics' reads the motion back."""

    class cfg:
        history_len = 2

    def __init__(self):
        self.predictor = torch.nn.Module()
        self.predictor.head = torch.nn.Linear(1, 1)

    def eval(self):
        return self

    def encode(self, tokens):
        return torch.zeros(tokens.shape[0], M, D)

    def rollout(self, z_ctx, a_ctx, a_future):
        realized = a_future[..., 0].clamp(max=PED_CAP_M)
        z = torch.zeros(a_future.shape[0], a_future.shape[1], M, D)
        z[..., 0, 0] = z_ctx[:, -1:, 0, 0] + torch.cumsum(realized, dim=1)
        return z

    def residual(self, a, z_t, z_next):
        motion = (z_next - z_t)[..., 0, 0]
        return (a[..., 0] - motion).abs() / 0.175      # normalised units: fwd half-range 0.175 m


class FakeEncoder:
    def preprocess(self, frames):
        return torch.zeros(len(frames), 3, 8, 8)

    def __call__(self, x):
        return torch.zeros(x.shape[0], M, 5)


class FixedProposer:
    def __init__(self, chunks):
        self.chunks = torch.as_tensor(chunks, dtype=torch.float32)

    def start(self, rng):
        return None

    def propose_batch(self, states, z_now, a_hist, k, score_fn):
        chunks = self.chunks[:k].expand(len(states), *self.chunks[:k].shape)
        self.scores = score_fn(chunks)[0]             # the task cost the policy hands every proposer
        return chunks


def chunk(fwd):
    return np.tile([fwd, 0.0, 0.0], (H, 1))


def policy(chunks, tau, fallback="wait"):
    p = SocialWMPolicy(LineWorld(), FakeEncoder(), FixedProposer(np.stack(chunks)), len(chunks), tau,
                       fallback=fallback, jpeg_quality=None)
    p.reset(EpisodeContext(spec={}, goal_setting="final_position", goal_xy=np.array([5.0, 0.0]),
                           route=np.zeros((2, 2))))
    return p


OBS = {"rgb": np.zeros((8, 8, 3), np.uint8), "pose": np.zeros(3, np.float32)}


def test_planner_takes_the_admissible_candidate_over_a_faster_one_the_residual_rejects():
    fast, slow = chunk(0.25), chunk(0.05)
    p = policy([fast, slow], tau=0.2)
    plan = p.plan(OBS)
    assert plan["cost"][0] < plan["cost"][1]                      # the fast one makes more nominal progress
    assert plan["c_safe"][0] > 0.2 > plan["c_safe"][1]             # but the imagined future says it is blocked
    np.testing.assert_allclose(p.act(OBS, {}), slow[0], atol=1e-6)


def test_the_proposer_is_handed_the_task_cost_of_its_candidates():
    fast, slow = chunk(0.25), chunk(0.05)
    p = policy([fast, slow], tau=None)
    plan = p.plan(OBS)
    torch.testing.assert_close(p.proposer.scores, plan["cost"])


def test_without_safety_evaluation_the_planner_takes_the_fastest():
    fast, slow = chunk(0.25), chunk(0.05)
    np.testing.assert_allclose(policy([fast, slow], tau=None).act(OBS, {}), fast[0], atol=1e-6)


def test_no_admissible_candidate_falls_back_to_waiting_or_the_least_blocked():
    faster, fast = chunk(0.25), chunk(0.15)
    waiting = policy([faster, fast], tau=0.1)
    np.testing.assert_array_equal(waiting.act(OBS, {}), np.zeros(3))
    assert waiting.episode_log()["fallback"].tolist() == [True]
    least = policy([faster, fast], tau=0.1, fallback="min_residual")
    np.testing.assert_allclose(least.act(OBS, {}), fast[0], atol=1e-6)


def test_kinematic_integration_turns_after_translating():
    chunks = torch.tensor([[[0.2, 0.0, np.pi / 2], [0.2, 0.0, 0.0]]])
    poses = integrate_chunk(chunks, torch.tensor([1.0, 1.0, 0.0]))
    np.testing.assert_allclose(poses[0, 1].numpy(), [1.2, 1.0, np.pi / 2], atol=1e-6)
    np.testing.assert_allclose(poses[0, 2].numpy(), [1.2, 1.2, np.pi / 2], atol=1e-6)


def test_position_cost_is_the_closest_approach_along_the_chunk():
    past = torch.tensor([[[0.25, 0, 0]] * 4])                      # overshoots a goal 0.5 m ahead
    assert position_cost(np.zeros(3), past, [0.5, 0.0]).item() == pytest.approx(0.0, abs=1e-6)


def test_geodesic_position_cost_prefers_the_door_over_the_wall():
    """Goal straight behind a wall with a door up at y ~ 5: the Euclidean cost picks the chunk
    that presses into the wall, the geodesic one the chunk that heads for the door."""
    from socialwm.sim import geodesic as G
    from socialwm.sim.floorplan import boxes_to_segments

    t = 0.1
    boxes = [(-t, -t, 8 + t, 0, 0, (200, 200, 200)), (-t, 6, 8 + t, 6 + t, 0, (200, 200, 200)),
             (-t, 0, 0, 6, 0, (200, 200, 200)), (8, 0, 8 + t, 6, 0, (200, 200, 200)),
             (3.95, 0, 4.05, 4.5, 0, (1, 1, 1)), (3.95, 5.5, 4.05, 6, 0, (1, 1, 1))]
    walls, _, _, polygons = boxes_to_segments(boxes)
    grid = G.build_grid(walls, polygons, (-t, -t, 8 + t, 6 + t), 0.25, 0.1)
    goal = np.array([5.0, 2.0])
    field = G.distance_field(grid, goal)
    pose = np.array([3.0, 2.0, 0.0])
    chunks = torch.tensor([[[0.25, 0.0, 0.0]] * 4,                 # east, into the wall
                           [[0.0, 0.0, np.pi / 2]] + [[0.25, 0.0, 0.0]] * 3])   # turn north, go
    assert int(torch.argmin(position_cost(pose, chunks, goal))) == 0
    geo = position_cost(pose, chunks, goal, field)
    assert int(torch.argmin(geo)) == 1
    assert float(geo.min()) > 3.0                                   # around through the door, not 2 m


def test_image_cost_prefers_the_candidate_whose_future_looks_like_the_goal():
    goal = torch.randn(M, D)
    z_future = torch.stack([torch.randn(H, M, D), goal.expand(H, M, D) + 0.01 * torch.randn(H, M, D)])
    assert int(torch.argmin(image_cost(z_future, goal))) == 1


@pytest.mark.parametrize("kind", ["cosine_max", "cosine_last", "cosine_token_max", "mse_last"])
def test_every_image_cost_ranks_the_chunk_that_ends_at_the_goal_first(kind):
    g = torch.Generator().manual_seed(0)
    m, d = 4, 32
    goal = torch.randn(m, d, generator=g)
    far = torch.randn(H, m, d, generator=g)
    arrives = torch.cat([torch.randn(H - 1, m, d, generator=g), goal[None] + 0.01 * torch.randn(1, m, d, generator=g)])
    cost = image_cost(torch.stack([far, arrives, far + 0.1]), goal, kind)
    assert cost.shape == (3,) and int(torch.argmin(cost)) == 1


def test_cosine_last_ignores_a_pass_by_that_cosine_max_rewards():
    g = torch.Generator().manual_seed(0)
    m, d = 4, 32
    goal = torch.randn(m, d, generator=g)
    passes = torch.cat([goal[None], torch.randn(H - 1, m, d, generator=g)])   # at the goal first, then away
    ends = torch.cat([torch.randn(H - 1, m, d, generator=g), goal[None] + 0.5 * torch.randn(1, m, d, generator=g)])
    z = torch.stack([passes, ends])
    assert int(torch.argmin(image_cost(z, goal, "cosine_max"))) == 0
    assert int(torch.argmin(image_cost(z, goal, "cosine_last"))) == 1
    with pytest.raises(ValueError, match="image cost"):
        image_cost(z, goal, "lpips")


def test_choose_rejects_unknown_fallback():
    with pytest.raises(ValueError, match="fallback"):
        choose(torch.tensor([1.0]), torch.tensor([0.0]), 0.5, fallback="panic")


def test_youden_threshold_is_the_best_point_of_every_threshold_tried():
    from socialwm.planner.calibrate import youden_threshold

    rng = np.random.default_rng(3)
    for _ in range(50):
        scores = rng.integers(0, 12, 80) * 0.25                            # many ties
        labels = rng.random(80) < 0.3
        best_t, best_j = np.inf, 0.0                                       # brute force, highest t on ties
        for t in np.unique(scores)[::-1]:
            j = np.sum(scores[labels] >= t) / labels.sum() - np.sum(scores[~labels] >= t) / (~labels).sum()
            if j > best_j:
                best_t, best_j = t, j
        assert youden_threshold(scores, labels) == best_t


def test_tau_calibration_separates_blocked_from_free_chunks():
    from socialwm.planner.calibrate import pick_tau

    rng = np.random.default_rng(0)
    free, blocked = rng.normal(0.2, 0.05, 500), rng.normal(0.8, 0.05, 100)
    c_safe, labels = np.concatenate([free, blocked]), np.r_[np.zeros(500, bool), np.ones(100, bool)]
    youden = pick_tau(c_safe, labels, "youden")
    assert free.max() < youden["tau"] <= blocked.min() and youden["auroc_chunks"] == 1.0
    assert youden["reject_free"] == 0.0 and youden["reject_blocked"] == 1.0
    q = pick_tau(c_safe, labels, "free_quantile", 0.9)
    assert q["tau"] == pytest.approx(np.quantile(free, 0.9)) and q["reject_free"] == pytest.approx(0.1, abs=0.01)
    # overlapping scores: the recall rule moves tau below Youden's point to reject 95% of the blocked chunks
    free, blocked = rng.normal(0.3, 0.1, 500), rng.normal(0.6, 0.15, 200)
    c_safe, labels = np.concatenate([free, blocked]), np.r_[np.zeros(500, bool), np.ones(200, bool)]
    youden, recall = pick_tau(c_safe, labels, "youden"), pick_tau(c_safe, labels, "blocked_recall", blocked_recall=0.95)
    assert recall["reject_blocked"] >= 0.95 > youden["reject_blocked"] and recall["tau"] < youden["tau"]
    assert recall["tau"] == blocked[blocked <= recall["tau"]].max()      # the highest such threshold: a blocked score
    assert np.mean(blocked > recall["tau"]) < 0.95                        # one step higher and the recall is lost


@pytest.mark.parametrize("tau", [None, 0.5])
def test_tau_calibration_reads_only_the_fields_of_its_cache_key(monkeypatch, tau):
    # stage 06 caches tau under the CALIBRATION_FIELDS of the planner config: a field calibration
    # read beyond them would let a changed setting reuse a stale tau
    import dataclasses

    from socialwm.planner import calibrate
    from socialwm.planner.config import PlannerConfig

    rng = np.random.default_rng(0)
    scores = np.r_[rng.normal(0.3, 0.1, 300), rng.normal(0.7, 0.1, 100)]
    labels = np.r_[np.zeros(300, bool), np.ones(100, bool)]
    monkeypatch.setattr(calibrate, "chunk_safety_costs", lambda wm, val, n, device, metric: (scores, labels))

    class Recorder:
        def __init__(self, cfg):
            self._cfg, self.read = cfg, set()

        def __getattr__(self, name):
            self.read.add(name)
            return getattr(self._cfg, name)

    cfg = Recorder(dataclasses.replace(PlannerConfig(), tau=tau, tau_rule="blocked_recall"))
    result = calibrate.calibrate_tau(None, None, cfg)
    assert cfg.read <= set(calibrate.CALIBRATION_FIELDS) and {"tau", "tau_rule"} <= cfg.read
    assert result["tau"] == (tau if tau is not None else calibrate.pick_tau(scores, labels, "blocked_recall")["tau"])
    assert set(calibrate.CALIBRATION_FIELDS) <= {f.name for f in dataclasses.fields(PlannerConfig)}


@pytest.mark.parametrize("conditioning", ["adaln_zero", "concat"])
@pytest.mark.parametrize("n_ctx", [1, 2, 3])
def test_the_shared_history_rollout_equals_the_batched_one(conditioning, n_ctx):
    from socialwm.planner.imagine import shared_rollout
    from socialwm.wm.config import WorldModelConfig
    from socialwm.wm.model import WorldModel

    torch.manual_seed(n_ctx)
    cfg = WorldModelConfig(tokens=4, dim=16, layers=2, heads=2, history_len=3, horizon_len=4,
                           conditioning=conditioning, action_emb_dim=8, id_hidden=16, id_token_dim=4)
    wm = WorldModel(cfg, token_dim=8, cache_tokens=4).eval()
    for p in wm.parameters():  # zero-init gates and heads would make every rollout the identity
        torch.nn.init.normal_(p, std=0.2)
    k = 5
    z_ctx = torch.randn(n_ctx, 4, 16)
    a_ctx = (torch.rand(n_ctx - 1, 3) - 0.5) * 0.2
    chunks = (torch.rand(k, 5, 3) - 0.5) * 0.4          # H = 5 > T: the window slides past the history
    with torch.inference_mode():
        ref = wm.rollout(z_ctx.expand(k, *z_ctx.shape), a_ctx.expand(k, *a_ctx.shape), chunks)
        got = shared_rollout(wm, z_ctx[None], a_ctx[None], chunks[None])[0]
    assert got.shape == ref.shape == (k, 5, 4, 16)
    assert torch.allclose(got, ref, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(got[0], got[1])            # the candidates do differ


def test_the_openvino_rollout_equals_torch_eager(tmp_path, monkeypatch):
    """planner.rollout_runtime = openvino: every context length, one history (compiled at its shape) and a batch
    of them (the dynamic model), equal to shared_rollout within fp32 tolerance; the IR saved once per (Tc, H)."""
    import tempfile

    from socialwm.planner.imagine import shared_rollout
    from socialwm.planner.rollout_runtime import OpenVINORollout
    from socialwm.wm.config import WorldModelConfig
    from socialwm.wm.model import WorldModel

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    torch.manual_seed(0)
    cfg = WorldModelConfig(tokens=4, dim=16, layers=2, heads=2, history_len=3, horizon_len=4, action_emb_dim=8,
                           id_hidden=16, id_token_dim=4)
    wm = WorldModel(cfg, token_dim=8, cache_tokens=4).eval()
    for p in wm.parameters():
        torch.nn.init.normal_(p, std=0.2)
    rollout = OpenVINORollout(wm)
    for n_ctx in (1, 2, 3):
        for b, k in ((1, 5), (3, 2), (1, 5)):
            z = torch.randn(b, n_ctx, 4, 16)
            a = (torch.rand(b, n_ctx - 1, 3) - 0.5) * 0.2
            chunks = (torch.rand(b, k, 4, 3) - 0.5) * 0.4
            with torch.inference_mode():
                want = shared_rollout(wm, z, a, chunks)
            got = rollout(z, a, chunks)
            assert got.shape == want.shape == (b, k, 4, 4, 16)
            assert float((got - want).abs().max()) <= 1e-4 * float(want.abs().max())
    saved = sorted(p.name for p in tmp_path.glob("socialwm_openvino/rollout_*/*"))
    assert saved == ["tc1_h4", "tc2_h4", "tc3_h4"]
    assert len(rollout.requests) == 6                                    # per Tc: B = 1 at its shape, and batches
    with pytest.raises(ValueError, match="Tc-1"):
        rollout(torch.randn(1, 2, 4, 16), torch.zeros(1, 2, 3), torch.zeros(1, 5, 4, 3))


def test_an_unknown_rollout_runtime_is_refused():
    from socialwm.planner.config import PlannerConfig

    with pytest.raises(ValueError):
        PlannerConfig(rollout_runtime="onnx")
    with pytest.raises(ValueError, match="rollout_runtime"):
        policy([chunk(0.1)], None).use_rollout_runtime("onnx")
