import math

import lightning as L
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from torch.utils.data import DataLoader, Dataset

from flona.config import CONFIG_DIR, HYDRA_VERSION_BASE
from flona.policies import ActionNormalizer, FloDiffPolicy, straight_line_reference

S, H = 32, 8  # image size and horizon of the tiny test model
TINY = dict(image_size=S, horizon=H, d_model=64, encoder=dict(name="test_efficientnet"),
            fusion=dict(num_layers=1, num_heads=2, dropout=0.0),
            unet=dict(down_dims=[16, 32], step_embed_dim=32), heads=dict(distance_hidden=[16], pose_hidden=[16]))


def tiny_policy(variant="loc", **overrides):
    return FloDiffPolicy(variant=variant, **{**TINY, **overrides})


def make_batch(b=4, seed=0):
    """A batch in the training contract: gently curving expert chunks at 0.045 m spacing."""
    g = torch.Generator().manual_seed(seed)
    heading = torch.cumsum((torch.rand(b, 1, generator=g) * 0.1 - 0.05).expand(b, H), dim=1)
    waypoints = torch.cumsum(0.045 * torch.stack([heading.cos(), heading.sin()], -1), dim=1)
    position = torch.rand(b, 2, generator=g) * 4 - 2
    yaw = torch.rand(b, generator=g) * 2 * math.pi - math.pi
    return dict(obs_images=torch.randn(b, 4, 3, S, S, generator=g), floor_plan=torch.randn(b, 3, S, S, generator=g),
                position=position, yaw=yaw,
                heading_point=position + 0.27 * torch.stack([yaw.cos(), yaw.sin()], -1),
                goal=torch.rand(b, 2, generator=g) * 4 - 2, waypoints=waypoints,
                distance=torch.rand(b, generator=g) * 5, goal_vector=torch.rand(b, 3, generator=g) * 2 - 1,
                route=torch.rand(b, 8, 2, generator=g) * 2 - 1)


def seeded(seed=0):
    return torch.Generator().manual_seed(seed)


class BatchList(Dataset):
    """Single samples cut from ``make_batch`` batches, for a DataLoader."""

    def __init__(self, n=8):
        self.batch = make_batch(n)

    def __len__(self):
        return self.batch["obs_images"].shape[0]

    def __getitem__(self, i):
        return {k: v[i] for k, v in self.batch.items()}


# ------------------------------------------------------------------ normaliser

def test_normalizer_round_trip_and_range():
    norm = ActionNormalizer()
    waypoints = make_batch()["waypoints"]
    actions = norm.encode(waypoints)
    assert actions.shape == waypoints.shape and actions.abs().max() <= 1.0
    # one frame straight ahead is the delta (1, 0) spacings: (1 + 2.5) / 7.5 * 2 - 1 along x, 0 across
    straight = torch.cumsum(torch.tensor([0.045, 0.0]).expand(1, H, 2), dim=1)
    torch.testing.assert_close(norm.encode(straight)[0, 3], torch.tensor([3.5 / 7.5 * 2 - 1, 0.0]))
    torch.testing.assert_close(norm.decode(actions), waypoints, atol=1e-6, rtol=1e-5)
    assert {"spacing", "low", "high"} <= set(norm.state_dict())


def test_normalizer_fit_and_clamped_share():
    norm = ActionNormalizer()
    waypoints = make_batch(16)["waypoints"]
    norm.fit(waypoints, quantile=0.0, margin=0.0)
    actions = norm.encode(waypoints)
    assert actions.min() == pytest.approx(-1.0, abs=1e-5) and actions.max() == pytest.approx(1.0, abs=1e-5)
    assert float(norm.clamped_share(actions)) == 0.0
    norm.fit(waypoints, quantile=0.1, margin=0.0)  # a tenth of the steps outside on each side
    assert 0.1 < float(norm.clamped_share(norm.encode(waypoints))) < 0.3  # about 2 x 10 % of the values


def test_sampling_counts_the_values_held_at_the_clip():
    policy = tiny_policy(inputs=dict(condition="relative"), action_prior="route")
    assert policy.clamped_share is None
    batch = {k: v for k, v in make_batch().items() if k not in ("waypoints", "distance")}
    policy.predict_action_chunk(batch, num_samples=2, generator=seeded())
    assert 0.0 <= policy.clamped_share <= 1.0


def test_the_plan_rays_join_the_relative_condition_unless_the_floor_plan_is_masked():
    """model.inputs.plan_rays: the batch must carry them, they widen the relative features and move c_t;
    loc_diff, which masks the floor plan, reads none."""
    policy = tiny_policy(inputs=dict(condition="relative", plan_rays=6))
    assert policy.relative_features == tiny_policy(inputs=dict(condition="relative")).relative_features + 6
    batch = make_batch()
    with pytest.raises(ValueError, match="batch lacks 'plan_rays'"):
        policy(batch)
    batch["plan_rays"] = torch.rand(4, 6, generator=seeded())
    prepared = policy._prepare(batch, policy._input_keys(training=True))
    cond = policy._encode(policy.net, prepared).cond
    prepared["plan_rays"] = prepared["plan_rays"].flip(0)
    assert not torch.allclose(cond, policy._encode(policy.net, prepared).cond)
    masked = tiny_policy("loc_diff", inputs=dict(condition="relative", plan_rays=6))
    assert not masked.uses_plan_rays and "plan_rays" not in masked._input_keys(training=True)


def test_the_deviation_weight_counts_samples_that_leave_the_prior_more():
    """model.loss_weights.deviation: the diffusion loss is a mean weighted by 1 + w x each expert chunk's largest
    distance from the prior; the logged diffusion_loss stays the plain mean."""
    kw = dict(inputs=dict(condition="relative"), action_prior="route")
    plain, weighted = tiny_policy(**kw), tiny_policy(**kw, loss_weights=dict(deviation=10.0))
    weighted.load_state_dict(plain.state_dict())
    batch = make_batch()
    batch["waypoints"][0] += torch.linspace(0, 1, H)[:, None]  # one chunk far off the route, the others near it
    loss_p, info_p = plain(batch, generator=seeded())
    loss_w, info_w = weighted(batch, generator=seeded())
    assert torch.allclose(info_p["diffusion_loss"], info_w["diffusion_loss"])
    assert not torch.allclose(loss_p, loss_w)
    with pytest.raises(ValueError, match="model.loss_weights.deviation"):
        tiny_policy(action_prior="none", loss_weights=dict(deviation=1.0))
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="model.loss_weights.deviation must be a finite number"):
            tiny_policy(**kw, loss_weights=dict(deviation=bad))


@pytest.mark.parametrize("reads", ["cond", "features"])
def test_the_residual_head_learns_the_chunk_mean_and_the_samples_are_built_on_it(monkeypatch, reads):
    """model.heads.residual: the head's squared error joins the loss, training drives the head alone to the expert,
    and a sampled chunk is the prior + the decoded (head mean + the diffusion's sample); on c_t or on the raw
    relative features (residual_input)."""
    kw = dict(inputs=dict(condition="relative"), action_prior="route", optimizer={"lr": 5e-3}, ema=dict(enabled=False),
              heads=dict(residual=True, residual_hidden=[64], residual_input=reads))
    policy = tiny_policy(**kw)
    batch = make_batch(4)
    batch["waypoints"][:2] += torch.linspace(0, 0.4, H)[:, None]  # two chunks leave the route

    def head_error():  # metres between the head's chunk (no diffusion) and the expert
        with torch.no_grad():
            prepared = policy._prepare(batch, policy._input_keys(training=True))
            mean = policy.net.chunk_mean(policy._encode(policy.net, prepared))
            chunk = policy.normalizer.decode(mean) + policy.prior(prepared)
        return (chunk - batch["waypoints"]).norm(dim=-1).mean().item()

    _, info = policy(batch, generator=seeded())
    assert "residual_loss" in info and info["residual_loss"] > 0
    optimizer, start = policy.configure_optimizers(), head_error()
    for _ in range(150):
        loss, _ = policy(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert head_error() < 0.3 * start, (start, head_error())
    # sampling: a diffusion sample of zeros leaves the head's mean on the prior
    monkeypatch.setattr(policy.diffusion, "sample", lambda unet, cond, n, h, g: torch.zeros(cond.shape[0] * n, h, 2))
    chunk = policy.predict_action_chunk(batch, num_samples=2, frame="robot")
    assert (chunk - batch["waypoints"]).norm(dim=-1).mean().item() == pytest.approx(head_error(), abs=1e-5)
    # no denoising (0 steps): the head's mean alone, whatever the diffusion would sample; steps again denoise
    monkeypatch.undo()
    policy.set_sampler(num_inference_steps=0)
    alone = policy.predict_action_chunk(batch, num_samples=2, frame="robot", generator=seeded())
    assert torch.allclose(alone, chunk, atol=1e-6)
    policy.set_sampler(num_inference_steps=3)
    assert not torch.allclose(policy.predict_action_chunk(batch, num_samples=2, frame="robot", generator=seeded()),
                              chunk, atol=1e-4)
    with pytest.raises(ValueError, match="needs the residual head"):
        tiny_policy().set_sampler(num_inference_steps=0)
    if reads == "features":  # the head reads no frame: other frames leave its chunk as it was
        policy.set_sampler(num_inference_steps=0)
        other = dict(batch, obs_images=torch.randn_like(batch["obs_images"]))
        assert torch.allclose(policy.predict_action_chunk(other, frame="robot"), alone, atol=1e-6)
    with pytest.raises(ValueError, match="model.loss_weights.residual must be a finite number"):
        tiny_policy(**kw, loss_weights=dict(residual=-1.0))
    with pytest.raises(ValueError, match="model.heads.residual_input=features reads the relative condition"):
        tiny_policy(heads=dict(residual=True, residual_input="features"))
    with pytest.raises(ValueError, match="model.heads.residual_input must be one of"):
        tiny_policy(heads=dict(residual=True, residual_input="frames"))


@pytest.mark.parametrize("reads", ["token", "features"])
def test_the_obstacle_head_reads_the_current_frame_and_adds_its_l1(reads):
    """model.heads.obstacle_columns: an auxiliary head reads each column's obstacle depth from the current
    frame (its token, or psi's feature map with obstacle_input=features); its L1 (metres, weighted by
    loss_weights.obstacle) joins the loss, the diffusion loss is unchanged, training batches must carry
    obstacle_depths, and inference needs none."""
    heads = dict(TINY["heads"], obstacle_columns=5, obstacle_hidden=[16], obstacle_input=reads)
    plain, aux = tiny_policy(), tiny_policy(heads=heads, loss_weights=dict(obstacle=0.5))
    aux.load_state_dict(plain.state_dict(), strict=False)  # the same networks but the head
    batch = make_batch()
    with pytest.raises(ValueError, match="obstacle_depths"):
        aux(batch, generator=seeded())
    batch["obstacle_depths"] = torch.rand(4, 5) * 3
    loss_p, info_p = plain(batch, generator=seeded())
    loss_a, info_a = aux(batch, generator=seeded())
    assert torch.allclose(info_p["diffusion_loss"], info_a["diffusion_loss"])
    with torch.no_grad():
        current = batch["obs_images"][:, -1]
        read = (aux.net.obstacle_head(aux.net.obs_encoder(batch["obs_images"])[:, -1]) if reads == "token" else
                aux.net.obstacle_head(aux.net.obs_encoder.encoder.feature_map(current, -2)))
        expected = (read - batch["obstacle_depths"]).abs().mean()
        aux.eval()
        torch.testing.assert_close(aux.obstacle_depths(current), read)
        aux.train()
    assert torch.allclose(info_a["obstacle_l1"], expected)
    assert torch.allclose(loss_a, loss_p + 0.5 * expected, atol=1e-6)
    # the head is psi's teacher only: the last frame's token alone feeds it
    moved = dict(batch, obs_images=batch["obs_images"].clone())
    moved["obs_images"][:, 0] += 1.0
    assert torch.allclose(aux(moved, generator=seeded())[1]["obstacle_l1"], info_a["obstacle_l1"])
    with pytest.raises(ValueError, match=r"batch\['obstacle_depths'\] must have shape \(4, 5\)"):
        aux(dict(batch, obstacle_depths=torch.rand(4, 6)), generator=seeded())
    inference = {k: v for k, v in batch.items() if k not in ("waypoints", "distance", "obstacle_depths")}
    assert aux.predict_action_chunk(inference, generator=seeded()).shape == (4, H, 2)
    with pytest.raises(ValueError, match="model.heads.obstacle_columns"):
        tiny_policy(heads=dict(TINY["heads"], obstacle_columns=-1))
    with pytest.raises(ValueError, match="model.heads.obstacle_input"):
        tiny_policy(heads=dict(TINY["heads"], obstacle_columns=5, obstacle_input="pixels"))
    with pytest.raises(ValueError, match="model.heads.obstacle_feature_index"):
        tiny_policy(heads=dict(TINY["heads"], obstacle_columns=5, obstacle_input="features", obstacle_feature_index=9))
    with pytest.raises(ValueError, match="model.loss_weights.obstacle"):
        tiny_policy(loss_weights=dict(obstacle=float("nan")))


def _depth_sensor(tmp_path, columns=6, depth_map="traversability", image_size=S):
    """A tiny obstacle-sensor checkpoint (an F3Loc column-depth network) for model.depth_sensor."""
    from flona.localization import F3LocLocalizer
    from test_localizer_integration import TINY_NET

    torch.manual_seed(0)
    sensor = F3LocLocalizer(num_columns=columns, fov=45.0, **TINY_NET)
    path = tmp_path / f"sensor_{depth_map}_{image_size}.ckpt"
    torch.save({"state_dict": sensor.state_dict(), "hyper_parameters": dict(sensor.hparams),
                "datamodule_hyper_parameters": {"image_size": image_size, "depth_map": depth_map}}, path)
    return str(path)


def test_the_depth_sensor_joins_the_condition_from_the_current_frame(tmp_path):
    """model.depth_sensor: the frozen sensor's column depths of the current frame join the relative condition;
    training reads them from the images, inference from the images or as camera_depths beside the tokens, and
    both give the same chunks; other depths give other chunks, the sensor is never trained,
    and a sensor that sees no furniture, reads other frames or an absolute condition is refused."""
    path = _depth_sensor(tmp_path)
    relative = dict(condition="relative")
    policy = tiny_policy(depth_sensor=path, inputs=relative)
    assert policy.sensor_columns == 6 and policy.relative_features == 3 + 2 * 8 + 6
    assert not any(p.requires_grad for p in policy.depth_sensor.parameters())
    assert all(not name.startswith("depth_sensor") for name, _ in policy.named_parameters() if _.requires_grad)
    batch = make_batch()
    loss, _ = policy(batch, generator=seeded())
    loss.backward()
    assert all(p.grad is None for p in policy.depth_sensor.parameters())
    current = batch["obs_images"][:, -1]
    depths = policy.camera_depths(current)
    assert depths.shape == (4, 6) and (depths >= 0).all()
    torch.testing.assert_close(depths, policy.depth_sensor.column_depths_eval(current))
    inference = {k: v for k, v in batch.items() if k not in ("waypoints", "distance")}
    images = inference["obs_images"]
    tokens = {**{k: v for k, v in inference.items() if k not in ("obs_images", "floor_plan")},
              "obs_tokens": policy.encode_frames(images.flatten(0, 1)).view(4, 4, -1),
              "plan_token": policy.encode_floor_plan(inference["floor_plan"])}
    expected = policy.predict_action_chunk(inference, 2, generator=[seeded(i) for i in range(4)], frame="robot")
    with pytest.raises(ValueError, match="camera_depths"):
        policy.predict_action_chunk(tokens, 2, generator=[seeded(i) for i in range(4)], frame="robot")
    got = policy.predict_action_chunk({**tokens, "camera_depths": depths}, 2,
                                      generator=[seeded(i) for i in range(4)], frame="robot")
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-5)
    farther = policy.predict_action_chunk({**tokens, "camera_depths": depths + 1.0}, 2,
                                          generator=[seeded(i) for i in range(4)], frame="robot")
    assert not torch.allclose(farther, expected)
    with pytest.raises(ValueError, match="reads no camera depths"):
        tiny_policy().camera_depths(current)
    with pytest.raises(ValueError, match="model.depth_sensor.*relative"):
        tiny_policy(depth_sensor=path, inputs=dict(condition="absolute"))
    from flona.errors import CheckpointError
    with pytest.raises(CheckpointError, match="floor-plan depths"):
        tiny_policy(depth_sensor=_depth_sensor(tmp_path, depth_map="floor_plan"), inputs=relative)
    with pytest.raises(CheckpointError, match="reads 64 px frames"):
        tiny_policy(depth_sensor=_depth_sensor(tmp_path, image_size=64), inputs=relative)
    with pytest.raises(CheckpointError, match="model.depth_sensor"):
        tiny_policy(depth_sensor=str(tmp_path / "missing.ckpt"), inputs=relative)


def test_normalizer_rejects_bad_input():
    with pytest.raises(ValueError, match="high > low"):
        ActionNormalizer(low=[1, 1], high=[0, 2])
    with pytest.raises(ValueError, match=r"\(B, H, 2\)"):
        ActionNormalizer().encode(torch.zeros(2, 8))


# ------------------------------------------------------------------ interfaces

@pytest.mark.parametrize("variant", ["naive", "loc", "loc_diff"])
def test_forward_and_prediction_shapes(variant):
    policy = tiny_policy(variant)
    loss, info = policy(make_batch())
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert ("pose_loss" in info) == (variant == "naive")
    assert (policy.net.plan_encoder is None) == (variant == "loc_diff")
    batch = make_batch(3)
    if variant == "naive":  # predicts its own pose: needs neither position nor heading point
        for key in ("position", "yaw", "heading_point"):
            batch.pop(key)
    assert policy.predict_action_chunk(batch).shape == (3, H, 2)
    assert policy.predict_action_chunk(batch, num_samples=5, average=False).shape == (3, 5, H, 2)


def test_prediction_is_placed_in_the_world_frame(monkeypatch):
    policy = tiny_policy("loc")
    forward = torch.tensor([[1.0, 0.0], [2.0, 0.5]]).expand(1, 1, 2, 2)  # robot frame, metres
    monkeypatch.setattr(policy, "_sample", lambda net, enc, n, gen, prior=None: forward.expand(enc.cond.shape[0], n, 2, 2))
    batch = make_batch(1)
    batch.update(position=torch.tensor([[2.0, 3.0]]), yaw=torch.tensor([math.pi / 2]))
    expected = torch.tensor([[[2.0, 4.0], [1.5, 5.0]]])
    torch.testing.assert_close(policy.predict_action_chunk(batch), expected)
    torch.testing.assert_close(policy.predict_action_chunk(batch, 2, average=False)[:, 1], expected)


def test_naive_places_the_chunk_at_its_predicted_pose(monkeypatch):
    policy = tiny_policy("naive")
    monkeypatch.setattr(policy, "_sample", lambda net, enc, n, gen, prior=None: torch.zeros(enc.cond.shape[0], n, H, 2))
    batch = make_batch(2)
    net = policy.net.eval()
    predicted = net.encode(net.obs_encoder(batch["obs_images"]), net.encode_floor_plan(batch["floor_plan"], None),
                           batch["goal"] / 0.045, None).pose
    chunk = policy.predict_action_chunk(batch)
    torch.testing.assert_close(chunk[:, 0], predicted[:, :2] * 0.045)


def test_robot_frame_chunk_is_the_world_chunk_seen_from_the_robot():
    policy = tiny_policy("loc")
    batch = make_batch(3)
    world = policy.predict_action_chunk(batch, generator=seeded())
    local = policy.predict_action_chunk(batch, generator=seeded(), frame="robot")
    c, s = torch.cos(batch["yaw"])[:, None], torch.sin(batch["yaw"])[:, None]
    placed = torch.stack([c * local[..., 0] - s * local[..., 1], s * local[..., 0] + c * local[..., 1]], -1)
    torch.testing.assert_close(placed + batch["position"][:, None], world)
    with pytest.raises(ValueError, match="frame"):
        policy.predict_action_chunk(batch, frame="map")


def test_straight_line_reference_stops_at_the_goal():
    ref = straight_line_reference(torch.tensor([[1.0, 1.0]]), torch.tensor([math.pi / 2]),
                                  torch.tensor([[1.0, 2.0]]), horizon=32, spacing=0.045)
    assert ref.shape == (1, 32, 2)
    torch.testing.assert_close(ref[0, 0], torch.tensor([0.045, 0.0]))
    torch.testing.assert_close(ref[0, -1], torch.tensor([1.0, 0.0]))  # 32 * 0.045 m > 1 m to the goal


def test_bad_batches_and_configs_are_refused():
    policy = tiny_policy("loc")
    batch = make_batch()
    batch["goal"][0, 0] = float("nan")
    with pytest.raises(ValueError, match=r"\[.goal.\] hold NaN"):
        policy(batch)
    batch = make_batch()
    batch["waypoints"] = batch["waypoints"][:, :4]
    with pytest.raises(ValueError, match="waypoints"):
        policy(batch)
    with pytest.raises(ValueError, match="lacks 'distance'"):
        policy({k: v for k, v in make_batch().items() if k != "distance"})
    with pytest.raises(ValueError, match=r"model\.encoder: unknown key\(s\) \['nam'\]"):
        tiny_policy(encoder={"nam": "resnet18"})
    with pytest.raises(ValueError, match="variant"):
        tiny_policy("nave")
    with pytest.raises(ValueError, match="divisible by 2"):
        tiny_policy(horizon=7)


# ------------------------------------------------------------------ behaviour

def test_floor_plan_matters_for_loc_but_not_for_loc_diff():
    batch = make_batch(2)
    other = {**batch, "floor_plan": torch.randn(2, 3, S, S)}
    for variant, same in (("loc_diff", True), ("loc", False)):
        policy = tiny_policy(variant)
        a = policy.predict_action_chunk(batch, generator=seeded())
        b = policy.predict_action_chunk(other, generator=seeded())
        assert torch.equal(a, b) == same, variant


def test_ddim_inference_is_deterministic_with_a_generator():
    policy = tiny_policy("loc", diffusion={"inference": "ddim", "num_inference_steps": 5})
    batch = make_batch(2)
    a = policy.predict_action_chunk(batch, num_samples=3, generator=seeded(1))
    assert torch.equal(a, policy.predict_action_chunk(batch, num_samples=3, generator=seeded(1)))


@pytest.mark.parametrize("variant", ["loc", "naive"])
def test_per_sample_generators_make_each_chunk_independent_of_the_batch(variant):
    policy = tiny_policy(variant)
    others, target = make_batch(16, seed=1), make_batch(1, seed=2)

    def chunk_at(row, seed=7):  # the target's chunks at ``row`` of a batch of 16, other rows random
        batch = {k: v.clone() for k, v in others.items()}
        for k in batch:
            batch[k][row] = target[k][0]
        generators = [seeded(100 + i) for i in range(16)]
        generators[row] = seeded(seed)
        return policy.predict_action_chunk(batch, num_samples=3, average=False, generator=generators)[row]

    first = chunk_at(0)
    assert torch.equal(first, chunk_at(5)) and torch.equal(first, chunk_at(15))
    copies = {k: v.expand(16, *v.shape[1:]).clone() for k, v in target.items()}
    rows = policy.predict_action_chunk(copies, num_samples=3, average=False, generator=[seeded(7) for _ in range(16)])
    assert all(torch.equal(first, row) for row in rows)
    # alone: the same noise, batched float arithmetic of another shape (it differs in the last bits)
    alone = policy.predict_action_chunk(target, num_samples=3, average=False, generator=[seeded(7)])[0]
    assert torch.allclose(alone, first, atol=1e-5)
    assert not torch.allclose(chunk_at(0, seed=8), first, atol=1e-3)
    with pytest.raises(ValueError, match="one per sample"):
        policy.predict_action_chunk(others, generator=[seeded(0)] * 3)


CACHED_CASES = [("loc", "absolute", "plan"), ("loc", "relative", "plan"), ("loc_diff", "absolute", "plan"),
                ("loc_diff", "relative", "plan"), ("naive", "absolute", "plan"), ("loc", "relative", "rgb_and_plan"),
                ("naive", "absolute", "rgb_and_plan")]


@pytest.mark.parametrize("variant, condition, plan_input", CACHED_CASES)
def test_precomputed_tokens_give_the_chunks_of_the_images(variant, condition, plan_input):
    """Frames encoded one by one and the floor-plan token encoded apart give the chunks of the image batch."""
    policy = tiny_policy(variant, floor_plan_input=plan_input, inputs=dict(condition=condition)).train()
    batch = make_batch(4)
    if variant == "naive":
        for key in ("position", "yaw", "heading_point"):
            batch.pop(key)
    images = batch["obs_images"]
    frames = torch.cat([policy.encode_frames(images[:, i]) for i in range(images.shape[1])])  # oldest first
    tokens = {"obs_tokens": frames.view(images.shape[1], 4, -1).transpose(0, 1)}
    if policy.plan_token_source == "plan":  # one scene's token for every row
        tokens["plan_token"] = policy.encode_floor_plan(batch["floor_plan"][:1]).expand(4, -1)
        batch["floor_plan"] = batch["floor_plan"][:1].expand(4, 3, S, S)
    elif policy.plan_token_source == "rgb_and_plan":
        tokens["plan_token"] = policy.encode_floor_plan(batch["floor_plan"], images[:, -1])
    cached = {**{k: v for k, v in batch.items() if k not in ("obs_images", "floor_plan")}, **tokens}
    for frame in ("world", "robot"):
        expected = policy.predict_action_chunk(batch, 3, average=False, frame=frame,
                                               generator=[seeded(10 + i) for i in range(4)])
        got = policy.predict_action_chunk(cached, 3, average=False, frame=frame,
                                          generator=[seeded(10 + i) for i in range(4)])
        torch.testing.assert_close(got, expected, rtol=0, atol=1e-5)
    assert policy.training  # the encoders ran in eval mode, the module's mode is kept


def test_precomputed_tokens_are_checked():
    policy = tiny_policy("loc", floor_plan_input="rgb_and_plan")
    batch = make_batch(2)
    tokens = policy.encode_frames(batch["obs_images"].flatten(0, 1)).view(2, 4, -1)
    with pytest.raises(ValueError, match="no 'plan_token'"):
        policy.predict_action_chunk({**batch, "obs_tokens": tokens})
    with pytest.raises(ValueError, match="current frame"):
        policy.encode_floor_plan(batch["floor_plan"])
    with pytest.raises(ValueError, match=r"obs_tokens.*\(2, 4, 64\)"):
        policy.predict_action_chunk({**batch, "obs_tokens": tokens[:, :3], "plan_token": tokens[:, 0]})
    with pytest.raises(ValueError, match=r"frames must have shape \(N, 3, 32, 32\)"):
        policy.encode_frames(batch["obs_images"])
    with pytest.raises(ValueError, match="loc_diff"):
        tiny_policy("loc_diff").encode_floor_plan(batch["floor_plan"])


def test_the_sampler_is_set_at_inference_time():
    torch.manual_seed(0)
    policy = tiny_policy("loc")
    batch = make_batch(2)
    ddpm = policy.predict_action_chunk(batch, 2, generator=seeded())
    policy.set_sampler("ddim", 3)
    assert len(policy.sample_scheduler.timesteps) == 3 and policy.diffusion_cfg.num_inference_steps == 3
    ddim = policy.predict_action_chunk(batch, 2, generator=seeded())
    assert not torch.allclose(ddim, ddpm, atol=1e-3)
    torch.manual_seed(0)  # the same weights, built with that sampler
    built = tiny_policy("loc", diffusion={"inference": "ddim", "num_inference_steps": 3})
    assert torch.equal(ddim, built.predict_action_chunk(batch, 2, generator=seeded()))
    policy.set_sampler("ddpm")  # the steps are kept
    assert len(policy.sample_scheduler.timesteps) == 3
    keys = ("evaluation.sampler", "evaluation.diffusion_steps")
    with pytest.raises(ValueError, match="evaluation.diffusion_steps must be an integer from 1 to .* \\(10\\)"):
        policy.set_sampler(None, 11, keys)
    with pytest.raises(ValueError, match="evaluation.sampler must be one of"):
        policy.set_sampler("euler", None, keys)
    with pytest.raises(ValueError, match="model.diffusion.num_inference_steps"):
        tiny_policy("loc", diffusion={"num_inference_steps": 0})


def test_tiny_model_overfits_a_few_samples():
    policy = tiny_policy("loc", optimizer={"lr": 5e-3})
    optimizer = policy.configure_optimizers()
    batch = make_batch(4)

    def seeded_loss():  # the training loss averaged over fixed noise draws
        with torch.no_grad():
            return sum(policy(batch, generator=seeded(s))[0].item() for s in range(8)) / 8

    start = seeded_loss()
    for _ in range(100):
        loss, _ = policy(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    end = seeded_loss()
    assert end < 0.3 * start, (start, end)


def _trainer(tmp_path, **kw):
    return L.Trainer(default_root_dir=tmp_path, accelerator="cpu", logger=False, enable_checkpointing=False,
                     enable_progress_bar=False, enable_model_summary=False, log_every_n_steps=1, **kw)


@pytest.mark.filterwarnings("ignore:.*LeafSpec.*")
def test_training_validation_and_checkpoint_round_trip(tmp_path):
    policy = tiny_policy("naive", normalizer={"spacing": 0.05, "low": [-3.0, -4.0], "high": [6.0, 4.0]},
                         ema={"enabled": True}, lr_scheduler={"name": "cosine", "warmup_epochs": 1},
                         val_num_samples=2)
    train = DataLoader(BatchList(8), batch_size=4)
    trainer = _trainer(tmp_path, max_epochs=2, limit_val_batches=1)
    trainer.fit(policy, train, DataLoader(BatchList(4), batch_size=4))
    assert trainer.global_step == 4
    factor = trainer.lr_scheduler_configs[0].scheduler.lr_lambdas[0]
    assert [round(factor(s), 6) for s in (0, 1, 2, 4)] == [0.5, 1.0, 1.0, 0.0]  # warm-up 2 steps, cosine to 0
    metrics = trainer.callback_metrics
    for key in ("train/loss", "val/diffusion_loss", "val/distance_error", "val/pose_error", "val/ade",
                "val/fde", "val/straight_ade", "val/straight_fde"):
        assert key in metrics and math.isfinite(float(metrics[key])), key
    ema_differs = any(not torch.equal(a, b) for a, b in zip(policy.ema_net.parameters(), policy.net.parameters()))
    assert ema_differs

    val = DataLoader(BatchList(4), batch_size=4)
    first = trainer.validate(policy, val, verbose=False)[0]
    assert trainer.validate(policy, val, verbose=False)[0] == first  # seeded validation noise

    path = tmp_path / "policy.ckpt"
    trainer.save_checkpoint(path)
    restored = FloDiffPolicy.load_from_checkpoint(path)
    assert float(restored.normalizer.spacing) == pytest.approx(0.05)
    torch.testing.assert_close(restored.normalizer.high, torch.tensor([6.0, 4.0]))
    batch = make_batch(2)
    policy.eval()
    torch.testing.assert_close(restored.predict_action_chunk(batch, generator=seeded()),
                               policy.predict_action_chunk(batch, generator=seeded()), rtol=0, atol=0)
    assert isinstance(torch.load(path, weights_only=True)["hyper_parameters"]["encoder"], dict)


# ------------------------------------------------------------------ configs

@pytest.mark.parametrize("name, variant", [("naive_flodiff", "naive"), ("loc_flodiff", "loc"),
                                           ("loc_diff", "loc_diff"), ("flodiff_base", "loc")])
def test_model_configs_compose_and_instantiate(name, variant):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base=HYDRA_VERSION_BASE):
        cfg = compose(config_name=None, overrides=[f"+model={name}", f"model.image_size={S}",
                                                   "model.encoder.name=test_efficientnet"])
    policy = instantiate(cfg.model)
    assert isinstance(policy, FloDiffPolicy) and policy.variant == variant
    assert policy.hparams["loss_weights"] == {"diffusion": 1.0, "distance": 0.001, "pose": 0.005, "obstacle": 0.1,
                                             "deviation": 0.0, "residual": 1.0}
    loss, _ = policy(make_batch(2) | {"waypoints": torch.zeros(2, 32, 2)})
    assert torch.isfinite(loss)


def test_relative_condition_reads_the_route_unless_the_floor_plan_is_masked():
    relative = dict(inputs=dict(condition="relative", route_points=8))
    batch = make_batch(3)
    moved = batch | {"route": batch["route"].flip(1)}
    for variant, matters in (("loc", True), ("loc_diff", False)):
        policy = tiny_policy(variant, **relative).eval()
        a = policy.predict_action_chunk(batch, generator=seeded())
        b = policy.predict_action_chunk(moved, generator=seeded())
        assert (not torch.allclose(a, b)) == matters, variant
    # the world coordinates no longer enter: shifting pose and goal together changes nothing
    policy = tiny_policy("loc", **relative).eval()
    shifted = batch | {"position": batch["position"] + 3.0, "goal": batch["goal"] + 3.0,
                       "heading_point": batch["heading_point"] + 3.0}
    torch.testing.assert_close(policy.predict_action_chunk(batch, generator=seeded(), frame="robot"),
                               policy.predict_action_chunk(shifted, generator=seeded(), frame="robot"))
    with pytest.raises(ValueError, match="model.inputs.condition"):
        tiny_policy("naive", **relative)
