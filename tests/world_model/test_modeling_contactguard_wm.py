"""ContactGuardWMPolicy built as lerobot-train builds it, on a real LeRobotDataset in tmp_path."""

import pytest
import torch
from helpers.datasets import make_dataset
from helpers.world_model import TINY_POLICY, batch_of, build_world_model

from lerobot_contactguard.world_model.modeling_contactguard_wm import _LATER_FIELDS

C, L = 3, 5


def _randomise_adaln(policy) -> None:
    """Leave AdaLN-zero's identity start so that the action visibly conditions every prediction."""
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for block in policy.predictor.blocks:
            block.ada[1].weight.copy_(0.05 * torch.randn(block.ada[1].weight.shape, generator=gen))


@pytest.fixture(scope="module")
def built(tiny_dataset_root):
    torch.manual_seed(0)
    policy, preprocessor, dataset = build_world_model(tiny_dataset_root, **TINY_POLICY)
    _randomise_adaln(policy)
    return policy.eval(), preprocessor, dataset


@pytest.fixture
def batch(built):
    _, preprocessor, dataset = built
    return batch_of(dataset, preprocessor, [4, 10, 30, 45])  # sample 45 (frame 21): targets 3-5 padded


def test_resolved_views_and_action(built):
    policy, _, _ = built
    assert policy.camera_keys == [f"observation.images.{c}" for c in ("top", "left_wrist", "right_wrist")]
    assert policy.action_dim == 14
    assert policy.config.action_feature_names == [f"joint_{i}.pos" for i in range(14)]


def test_first_rollout_step_equals_the_teacher_forced_prediction(built, batch):
    policy, _, _ = built
    with torch.no_grad():
        z = policy.encode(policy.stack_views(batch))  # (B, C+L, D)
        teacher, _ = policy.predict_teacher_forced(z, batch["action"])  # (B, L, D)
        for i in range(L):
            rolled = policy.rollout(z[:, i : i + C], batch["action"][:, i:])  # (B, L-i, D)
            torch.testing.assert_close(rolled[:, 0], teacher[:, i], rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(
                policy.predict_next(z[:, i : i + C], batch["action"][:, i]), teacher[:, i]
            )
        rolled = policy.rollout(z[:, :C], batch["action"])
        # later steps see predictions, not real latents: they differ from teacher forcing
        assert not torch.allclose(rolled[:, 1:], teacher[:, 1:], atol=1e-6)


def test_rollout_slides_its_own_predictions_into_the_context(built, batch):
    policy, _, _ = built
    with torch.no_grad():
        context = policy.encode(policy.stack_views(batch))[:, :C]
        actions = batch["action"][:, :4]
        rolled = policy.rollout(context, actions)  # (B, 4, D)
        window = context
        for k in range(4):
            step = policy.predict_next(window, actions[:, k])
            torch.testing.assert_close(rolled[:, k], step, rtol=1e-5, atol=1e-6)
            window = torch.cat([window[:, 1:], step[:, None]], dim=1)
        other = policy.rollout(context, actions.flip(0))
        assert not torch.allclose(other, rolled)  # the actions drive the rollout


def test_a_later_frame_never_changes_an_earlier_prediction(built, batch):
    policy, _, _ = built
    with torch.no_grad():
        z = policy.encode(policy.stack_views(batch))
        base, _ = policy.predict_teacher_forced(z, batch["action"])
        for j in range(C + L - 1):  # perturb window frame j
            z2 = z.clone()
            z2[:, j] += torch.randn_like(z2[:, j])
            pred, _ = policy.predict_teacher_forced(z2, batch["action"])
            for i in range(L):  # target i is frame i+C, predicted from frames i .. i+C-1
                changed = not torch.allclose(pred[:, i], base[:, i])
                assert changed == (i <= j <= i + C - 1), (i, j)


def test_padded_targets_and_actions_carry_no_loss(built, tiny_dataset_root):
    policy, preprocessor, dataset = built
    batch = batch_of(dataset, preprocessor, [21])  # frames 19..26 of a 24-frame episode: targets 2..4 padded
    assert batch["observation.images.top_is_pad"][0].tolist() == [False] * 5 + [True] * 3
    with torch.no_grad():
        _, info = policy(batch)
        padded = {k: v.clone() if torch.is_tensor(v) else v for k, v in batch.items()}
        for key in policy.camera_keys:
            padded[key][:, 5:] = torch.rand_like(padded[key][:, 5:])  # padded target frames
        assert policy(padded)[1]["loss_pred"] == pytest.approx(info["loss_pred"], rel=1e-6)
        padded["action_is_pad"][:, 1] = True  # target 1 (frame 4) loses its action: no loss either
        for key in policy.camera_keys:
            padded[key][:, 4] = torch.rand_like(padded[key][:, 4])
        masked = policy(padded)[1]
        unmasked = {**padded, "action_is_pad": batch["action_is_pad"]}
        assert masked["valid_targets"] == pytest.approx(1 / 5)
        assert policy(unmasked)[1]["loss_pred"] != pytest.approx(masked["loss_pred"], rel=1e-4)


def test_a_strided_sample_holds_frames_s_apart_and_the_last_action_of_each_step(built, tiny_dataset_root):
    _, _, plain = built
    _, _, strided = build_world_model(tiny_dataset_root, **TINY_POLICY, frame_stride=2)
    sample, key = strided[8], "observation.images.left_wrist"  # frame 8 of episode 0: frames 4, 6, ..., 18
    frames = [plain[i][key][C - 1] for i in range(4, 19, 2)]  # each plain sample's frame t
    torch.testing.assert_close(sample[key], torch.stack(frames))
    torch.testing.assert_close(
        sample["action"], torch.stack([plain[i]["action"][0] for i in (9, 11, 13, 15, 17)])
    )
    late = strided[20]  # frames 16 .. 30 of a 24-frame episode: targets at 24, 26, 28, 30 padded
    assert late[f"{key}_is_pad"].tolist() == [False] * 4 + [True] * 4
    assert late["action_is_pad"].tolist() == [False, False, True, True, True]  # actions 21, 23 of 0..23


def test_short_training_lowers_prediction_loss_and_keeps_the_latent_spread(tiny_dataset_root):
    """SIGReg's statistic scales with the batch (N * integral): at batch 16 instead of the paper's 64 its
    weight is raised so that collapsing costs what it costs in the paper's setting."""
    torch.manual_seed(0)
    policy, preprocessor, dataset = build_world_model(
        tiny_dataset_root, **TINY_POLICY, optimizer_lr=2e-3, sigreg_weight=0.5
    )
    optimizer = policy.config.get_optimizer_preset().build(policy.parameters())
    loader = torch.utils.data.DataLoader(dataset, batch_size=16, shuffle=True, drop_last=True)
    batches = [preprocessor(raw) for raw in loader]  # decode once, train 6 epochs of 4 batches
    losses, stds = [], []
    policy.train()
    for _ in range(6):
        for batch in batches:
            loss, info = policy(batch)
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
            optimizer.step()
            losses.append(info["loss_pred"])
            stds.append(info["latent_std"])
    first, last = sum(losses[:4]) / 4, sum(losses[-4:]) / 4
    assert last < 0.5 * first, losses
    # A collapsing encoder shrinks its features below BatchNorm's eps, and the latent's std falls with
    # them (sigreg_weight=0.09 at this batch size: about 0.2); here it must stay near unit scale.
    assert sum(stds[-4:]) / 4 > 0.6, stds
    with torch.no_grad():
        z = policy.encode(policy.stack_views(batches[0]))  # (B, C+L, D)
    per_dim_std = z.flatten(0, 1).std(dim=0)  # (D,)
    assert (per_dim_std > 0.3).float().mean() > 0.9, per_dim_std


def test_with_state_predicts_the_next_state(tiny_dataset_root):
    torch.manual_seed(0)
    policy, preprocessor, dataset = build_world_model(tiny_dataset_root, **TINY_POLICY, use_state=True)
    batch = batch_of(dataset, preprocessor, [4, 30])
    loss, info = policy(batch)
    assert "loss_state" in info and loss.requires_grad
    with torch.no_grad():
        z = policy.encode(policy.stack_views(batch))
        state = batch["observation.state"][:, :C]
        latents, states = policy.rollout(z[:, :C], batch["action"], state=state, return_state=True)
    assert latents.shape == (2, L, 192) and states.shape == (2, L, 14)
    with pytest.raises(ValueError, match=r"uses state \(use_state=True\): pass `state`"):
        policy.rollout(z[:, :C], batch["action"])


# ----- bad input ---------------------------------------------------------------------------------------


def test_dataset_without_images_is_rejected_naming_its_features(tmp_path):
    make_dataset(tmp_path / "noimg", n_episodes=1, n_frames=8, with_images=False)
    with pytest.raises(ValueError, match=r"at least one image feature.*'observation.state': 'STATE'"):
        build_world_model(tmp_path / "noimg", **TINY_POLICY)


def test_unknown_view_name_lists_the_available_ones(tiny_dataset_root):
    with pytest.raises(
        ValueError, match=r"\['observation.images.front'\].*available: \['observation.images.top'"
    ):
        build_world_model(tiny_dataset_root, **TINY_POLICY, camera_keys=["observation.images.front"])


def test_a_view_subset_is_used_in_the_given_order(tiny_dataset_root):
    keys = ["observation.images.right_wrist", "observation.images.top"]
    policy, _, _ = build_world_model(tiny_dataset_root, **TINY_POLICY, camera_keys=keys)
    assert policy.camera_keys == keys


def test_context_longer_than_the_episodes_is_rejected(tmp_path):
    make_dataset(tmp_path / "short", n_episodes=2, n_frames=3)
    with pytest.raises(
        ValueError, match=r"n_context=3 needs episodes of at least 4 frames.*longest episode has 3"
    ):
        build_world_model(tmp_path / "short", **TINY_POLICY)


def test_batch_with_too_few_frames_names_key_and_expected_count(built, batch):
    policy, _, _ = built
    batch["observation.images.top"] = batch["observation.images.top"][:, :6]
    with pytest.raises(ValueError, match=r"batch\['observation.images.top'\].*expected 8 frames"):
        policy(batch)


def test_action_of_the_wrong_size_names_expected_and_got(built, batch):
    policy, _, _ = built
    batch["action"] = batch["action"][..., :13]
    with pytest.raises(ValueError, match=r"action dimension 13; expected 14"):
        policy(batch)
    with pytest.raises(ValueError, match=r"actions must be \(B, K, A\) with A=14, got \(4, 5, 13\)"):
        policy.rollout(torch.zeros(4, C, 192), batch["action"])
    with pytest.raises(ValueError, match=r"context must be \(B, C=3, D=192\), got \(4, 2, 192\)"):
        policy.rollout(torch.zeros(4, 2, 192), torch.zeros(4, 5, 14))


@pytest.mark.parametrize("key", ["observation.images.left_wrist", "action"])
def test_nan_in_a_batch_names_the_key(built, batch, key):
    policy, _, _ = built
    batch[key].view(-1)[7] = float("nan")
    with pytest.raises(ValueError, match=rf"batch\['{key}'\] contains NaN"):
        policy(batch)


def test_missing_camera_in_an_observation_is_named(built):
    policy, _, _ = built
    obs = {"observation.images.top": torch.rand(1, 3, 32, 32)}
    with pytest.raises(KeyError, match=r"lacks camera keys \['observation.images.left_wrist'"):
        policy.encode_observation(obs)


def test_it_is_not_a_control_policy(built, batch):
    policy, _, _ = built
    with pytest.raises(NotImplementedError, match="contactguard_wm is a world model, not a control policy"):
        policy.select_action(batch)
    with pytest.raises(NotImplementedError, match="not a control policy"):
        policy.predict_action_chunk(batch)


# ----- residual prediction and open-loop training -----------------------------------------------------------
@pytest.fixture(scope="module")
def residual_open_loop(tiny_dataset_root):
    torch.manual_seed(0)
    policy, preprocessor, dataset = build_world_model(
        tiny_dataset_root, **TINY_POLICY, residual=True, open_loop_training=True
    )
    _randomise_adaln(policy)
    return policy.eval(), preprocessor, dataset


def test_a_residual_head_that_outputs_zero_keeps_the_last_latent(residual_open_loop, batch):
    policy, _, _ = residual_open_loop
    with torch.no_grad():
        context = policy.encode(policy.stack_views(batch))[:, :C]  # (B, C, D)
        moving = policy.rollout(context, batch["action"])
        assert not torch.allclose(moving, context[:, -1:].expand_as(moving))
        head_out = policy.predictor.head[2]
        saved = head_out.weight.clone(), head_out.bias.clone()
        head_out.weight.zero_(), head_out.bias.zero_()
        try:
            still = policy.rollout(context, batch["action"])  # (B, L, D)
            step = policy.predict_next(context, batch["action"][:, 0])
        finally:
            head_out.weight.copy_(saved[0]), head_out.bias.copy_(saved[1])
    assert torch.equal(still, context[:, -1:].expand_as(still))
    assert torch.equal(step, context[:, -1])


@pytest.mark.parametrize("residual", [False, True])
def test_open_loop_predictions_are_the_rollout(built, residual_open_loop, batch, residual):
    policy = (residual_open_loop if residual else built)[0]
    with torch.no_grad():
        z = policy.encode(policy.stack_views(batch))  # (B, C+L, D)
        open_loop, _ = policy.predict_open_loop(z, batch["action"])  # (B, L, D)
        torch.testing.assert_close(open_loop, policy.rollout(z[:, :C], batch["action"]), rtol=1e-5, atol=1e-5)
        z_later = z.clone()
        z_later[:, C:] += 1.0  # real target latents are never inputs of an open-loop prediction
        assert torch.equal(policy.predict_open_loop(z_later, batch["action"])[0], open_loop)


def test_open_loop_training_loss_is_the_rollout_error(residual_open_loop, batch):
    policy, _, _ = residual_open_loop
    with torch.no_grad():
        _, info = policy(batch)
        z = policy.encode(policy.stack_views(batch))
        rolled = policy.rollout(z[:, :C], batch["action"])
        teacher, _ = policy.predict_teacher_forced(z, batch["action"])
    valid = policy._target_mask(batch)  # (B, L): the last sample's final targets are past its episode

    def masked_mse(pred):
        return ((pred - z[:, C:]) ** 2).mean(-1)[valid].mean().item()

    assert info["loss_pred"] == pytest.approx(masked_mse(rolled), rel=1e-4)
    assert info["loss_pred"] != pytest.approx(masked_mse(teacher), rel=1e-3)


def test_contact_windows_weigh_contact_weight_times_the_others(tiny_dataset_root):
    torch.manual_seed(0)
    policy, preprocessor, dataset = build_world_model(
        tiny_dataset_root, contact_weight=5.0, contact_action_names=["joint_3.pos"], **TINY_POLICY
    )
    policy.eval()
    batch = batch_of(dataset, preprocessor, [2, 6, 30, 50])  # no padded target
    batch["action"][:, :, 3] = 0.0  # joint 3 still: no contact window ...
    batch["action"][1, 3:, 3] = 0.6  # ... but sample 1 (moves 0.6 > 0.5) and sample 3 (by 2.0)
    batch["action"][3, 2:, 3] = -2.0
    for key in policy.camera_keys:  # sample 1's targets unlike its context: its error stands out
        batch[key][1, C:] = torch.rand_like(batch[key][1, C:])
    assert policy.contact_windows(batch["action"]).tolist() == [False, True, False, True]
    with torch.no_grad():
        _, info = policy(batch)
        z = policy.encode(policy.stack_views(batch))
        pred, _ = policy.predict_teacher_forced(z, batch["action"])
    per_sample = ((pred - z[:, C:]) ** 2).mean((-1, -2))  # (B,)
    weights = torch.tensor([1.0, 5.0, 1.0, 5.0])
    assert info["loss_pred"] == pytest.approx(((per_sample * weights).sum() / weights.sum()).item(), rel=1e-5)
    assert info["loss_pred"] != pytest.approx(per_sample.mean().item(), rel=1e-2)  # not the uniform mean
    assert info["contact_windows"] == pytest.approx(0.5)


def test_a_contact_weight_without_a_gripper_action_is_refused_naming_the_actions(tiny_dataset_root):
    with pytest.raises(ValueError, match=r"no action name contains 'gripper' \(\['joint_0.pos'"):
        build_world_model(tiny_dataset_root, contact_weight=5.0, **TINY_POLICY)


# ----- rollout fast path -------------------------------------------------------------------------------------
def _module_rollout(policy, context, actions, state=None):
    """The rollout through the modules (``predict_open_loop``, i.e. ``_step``): the float32 reference."""
    z, next_state = policy.predict_open_loop(context, actions, state)  # reads only the C context latents
    return (z, next_state) if state is not None else z


def _paper_predictor_policy(seed: int = 0):
    """The paper's predictor (D=192, 4 blocks, 8 x 64 heads, FFN 1024) behind a tiny encoder."""
    from helpers.tiny_guard import tiny_world_model  # noqa: F401  (helpers on the path)
    from lerobot.configs.types import FeatureType, PolicyFeature

    from lerobot_contactguard.world_model import ContactGuardWMConfig, ContactGuardWMPolicy

    config = ContactGuardWMConfig(
        image_size=32,
        encoder_kwargs={"depth": 1, "patch_size": 8},
        sigreg_directions=8,
        device="cpu",
        input_features={"observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, 32, 32))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
    )
    torch.manual_seed(seed)
    policy = ContactGuardWMPolicy(config)
    with torch.no_grad():
        for block in policy.predictor.blocks:  # trained-like modulation
            block.ada[1].weight.normal_(0.0, 0.02)
    return policy.eval()


@pytest.mark.parametrize("batch_size", [1, 4])
def test_float32_rollout_is_the_module_path_bit_for_bit(batch_size):
    policy = _paper_predictor_policy()
    gen = torch.Generator().manual_seed(1)
    context = torch.randn(batch_size, 3, 192, generator=gen)
    actions = torch.randn(batch_size, 30, 14, generator=gen)
    with torch.inference_mode():
        assert torch.equal(policy.rollout(context, actions), _module_rollout(policy, context, actions))
    with torch.no_grad():  # and outside inference mode, explicitly asking for float32
        fast = policy.rollout(context, actions, dtype=torch.float32)
        assert torch.equal(fast, _module_rollout(policy, context, actions))


def test_float32_rollout_with_state_is_the_module_path_bit_for_bit():
    from helpers.tiny_guard import tiny_world_model

    policy = tiny_world_model(use_state=True)
    gen = torch.Generator().manual_seed(2)
    context, state = torch.randn(3, 3, 16, generator=gen), torch.randn(3, 3, 14, generator=gen)
    actions = torch.randn(3, 12, 14, generator=gen)
    with torch.inference_mode():
        z, s = policy.rollout(context, actions, state, return_state=True)
        z_ref, s_ref = _module_rollout(policy, context, actions, state)
    assert torch.equal(z, z_ref) and torch.equal(s, s_ref)


def test_bfloat16_rollout_stays_close_to_float32_in_latents_and_p_fail():
    """The approximate bfloat16 option at the paper's predictor size and K=30: the error grows along the
    rollout (bfloat16 residual stream, fed back K times): a few percent of the latent's norm on average,
    under 35% for the worst of 64 sequences at K=30; a fitted probe's P(fail) moves by 0.05 at the median, under 0.25 at worst (measured: 0.13)."""
    import numpy as np

    from lerobot_contactguard.probe import FailureProbe

    policy = _paper_predictor_policy()
    gen = torch.Generator().manual_seed(3)
    n = 64
    context = torch.randn(n, 3, 192, generator=gen)
    actions = torch.randn(n, 30, 14, generator=gen)
    with torch.inference_mode():
        exact = policy.rollout(context, actions)
        approx = policy.rollout(context, actions, dtype=torch.bfloat16)
    assert approx.dtype == torch.float32 and approx.shape == exact.shape
    relative = (approx - exact).norm(dim=-1) / exact.norm(dim=-1)  # (N, K)
    assert relative[:, 0].max() < 0.02, relative[:, 0].max()  # one step: bfloat16 rounding only
    assert relative.mean() < 0.08, relative.mean()
    assert relative.max() < 0.35, relative.max()
    assert not torch.equal(approx, exact)  # it is an approximation, not the float32 path
    # a probe fit on the float32 end latents to separate two halves of the action sequences
    labels = (actions[:, :, 0].mean(1) > actions[:, :, 0].mean()).numpy().astype(int)
    probe = FailureProbe().fit(exact[:, -1].double().numpy(), labels)
    p_exact = probe.predict_proba(exact[:, -1].double().numpy())
    p_approx = probe.predict_proba(approx[:, -1].double().numpy())
    gap = np.abs(p_exact - p_approx)
    assert np.median(gap) < 0.05 and gap.max() < 0.25, (np.median(gap), gap.max())


def test_bfloat16_weights_are_recast_when_the_parameters_change():
    policy = _paper_predictor_policy()
    gen = torch.Generator().manual_seed(4)
    context, actions = torch.randn(1, 3, 192, generator=gen), torch.randn(1, 5, 14, generator=gen)
    with torch.inference_mode():
        before = policy.rollout(context, actions, dtype=torch.bfloat16)
        assert torch.equal(before, policy.rollout(context, actions, dtype=torch.bfloat16))  # cached
    with torch.no_grad():
        policy.predictor.head[2].bias.add_(1.0)
    with torch.inference_mode():
        after = policy.rollout(context, actions, dtype=torch.bfloat16)
    assert (after - before).mean() > 0.5
    with pytest.raises(ValueError, match="rollout dtype"):
        policy.rollout(context, actions, dtype=torch.float64)


# the config fields the first saved world models had, runtime fields aside: every fingerprint covers them
FIRST_FIELDS = frozenset(
    [
        "action_feature_names",
        "camera_keys",
        "depth",
        "encoder_kwargs",
        "encoder_name",
        "ffn_dim",
        "head_dim",
        "head_hidden_mult",
        "heads",
        "image_size",
        "input_features",
        "latent_dim",
        "n_context",
        "n_obs_steps",
        "n_targets",
        "normalization_mapping",
        "open_loop_training",
        "optimizer_betas",
        "optimizer_grad_clip_norm",
        "optimizer_lr",
        "optimizer_weight_decay",
        "output_features",
        "residual",
        "scheduler_decay_lr",
        "scheduler_decay_steps",
        "scheduler_warmup_steps",
        "sigreg_directions",
        "sigreg_knots",
        "sigreg_seed",
        "sigreg_t_max",
        "sigreg_weight",
        "state_loss_weight",
        "type",
        "use_peft",
        "use_state",
    ]
)


def test_every_config_field_added_since_the_first_models_is_kept_out_of_their_fingerprint():
    """A field added to the config (here or in lerobot's PreTrainedConfig) enters the fingerprint of every world
    model saved before it, so their stage-2 outputs and guards would refuse them: each must be a runtime field
    or a later one in ``_LATER_FIELDS``, with the value every earlier model had."""
    import draccus
    from lerobot.configs.policies import PreTrainedConfig

    from lerobot_contactguard.world_model import ContactGuardWMConfig
    from lerobot_contactguard.world_model.modeling_contactguard_wm import _RUNTIME_FIELDS

    encoded = draccus.encode(ContactGuardWMConfig(), PreTrainedConfig)
    covered = {k for k in encoded if k not in _RUNTIME_FIELDS and k not in _LATER_FIELDS}
    assert covered - FIRST_FIELDS == set(), "new config fields: add them to _LATER_FIELDS or _RUNTIME_FIELDS"
    assert set(_LATER_FIELDS) <= set(encoded)


@pytest.mark.parametrize("key", sorted(_LATER_FIELDS))
def test_a_config_json_from_before_a_later_field_keeps_its_fingerprint(tmp_path, key):
    """A world model saved before a config field existed (its config.json lacks it) loads with the value every
    such model had and the fingerprint its stage-2 outputs and guards recorded (they refuse a world model whose
    fingerprint differs); a field that changes what the model computes or trains changes the fingerprint."""
    import json

    from helpers.tiny_guard import tiny_world_model

    from lerobot_contactguard.world_model import load_world_model, save_world_model

    model = tiny_world_model()
    save_world_model(model, tmp_path / "old")
    config = json.loads((tmp_path / "old" / "config.json").read_text())
    assert config.pop(key) == _LATER_FIELDS[key]
    (tmp_path / "old" / "config.json").write_text(json.dumps(config))
    old = load_world_model(tmp_path / "old")
    assert getattr(old.config, key) == _LATER_FIELDS[key] and old.fingerprint() == model.fingerprint()
    old.config.contact_weight = 4.0  # trained otherwise: another model
    assert old.fingerprint() != model.fingerprint()


def test_a_config_json_without_forecast_landmarks_loads_its_forecaster_as_the_linear_one(tmp_path):
    """World models saved before the kernel forecaster carry a linear one and no forecast_landmarks: they
    load strictly as linear, with the fingerprint their guards recorded."""
    import json

    from helpers.tiny_guard import tiny_world_model

    from lerobot_contactguard.train_predictor import with_forecaster
    from lerobot_contactguard.world_model import load_world_model, save_world_model

    model = with_forecaster(tiny_world_model(), horizon=5)
    model.forecaster.weight.normal_()
    save_world_model(model, tmp_path / "old")
    config = json.loads((tmp_path / "old" / "config.json").read_text())
    assert config.pop("forecast_landmarks") == 0
    (tmp_path / "old" / "config.json").write_text(json.dumps(config))
    old = load_world_model(tmp_path / "old")
    assert old.forecaster.n_landmarks == 0 and torch.equal(old.forecaster.weight, model.forecaster.weight)
    assert old.fingerprint() == model.fingerprint()
    kernel = with_forecaster(tiny_world_model(), horizon=5, landmarks=16)
    assert kernel.forecaster.landmarks.shape[0] == 16 and kernel.fingerprint() != model.fingerprint()


def test_a_forecaster_with_the_plan_residual_saves_and_reloads_strictly(tmp_path):
    """Its plan map and the residual's scales and ranges are buffers of model.safetensors; config.json's
    forecast_plan_residual rebuilds them, and a config.json without the field loads without the residual."""
    import json

    from helpers.tiny_guard import tiny_world_model

    from lerobot_contactguard.train_predictor import with_forecaster
    from lerobot_contactguard.world_model import load_world_model, save_world_model

    model = with_forecaster(tiny_world_model(), horizon=5, plan_residual=True)
    for name in ("weight", "plan_weight", "plan_bias", "feature_scale", "summary_high"):
        getattr(model.forecaster, name).uniform_(0.5, 1.0)
    model.forecaster.fitted.fill_(True)
    save_world_model(model, tmp_path / "residual")
    config = json.loads((tmp_path / "residual" / "config.json").read_text())
    assert config["forecast_plan_residual"] is True
    loaded = load_world_model(tmp_path / "residual")
    assert loaded.forecaster.plan_residual and loaded.fingerprint() == model.fingerprint()
    z = torch.randn(2, model.config.latent_dim)
    actions = torch.randn(2, 5, model.action_dim)
    assert torch.equal(loaded.forecaster(z, actions), model.forecaster(z, actions))
    plain = with_forecaster(tiny_world_model(), horizon=5)
    save_world_model(plain, tmp_path / "plain")
    config = json.loads((tmp_path / "plain" / "config.json").read_text())
    assert config.pop("forecast_plan_residual") is False  # as every model saved before the field has it
    (tmp_path / "plain" / "config.json").write_text(json.dumps(config))
    old = load_world_model(tmp_path / "plain")
    assert (
        not old.forecaster.plan_residual and old.fingerprint() == plain.fingerprint() != model.fingerprint()
    )


def test_a_forecaster_reading_chunk_segments_saves_and_reloads_strictly(tmp_path):
    """config.json's forecast_segments rebuilds the forecaster's input size; a config.json without the field
    loads the whole-chunk forecaster that every model saved before it has."""
    import json

    from helpers.tiny_guard import tiny_world_model

    from lerobot_contactguard.train_predictor import with_forecaster
    from lerobot_contactguard.world_model import load_world_model, save_world_model

    model = with_forecaster(tiny_world_model(), horizon=6, segments=3)
    a, d = model.action_dim, model.config.latent_dim
    assert model.forecaster.weight.shape == (d, d + 4 * a)  # [z_t, s, m_1, m_2, m_3]
    for name in ("weight", "bias", "feature_scale", "summary_high"):
        getattr(model.forecaster, name).uniform_(0.5, 1.0)
    model.forecaster.fitted.fill_(True)
    save_world_model(model, tmp_path / "parts")
    assert json.loads((tmp_path / "parts" / "config.json").read_text())["forecast_segments"] == 3
    loaded = load_world_model(tmp_path / "parts")
    assert loaded.forecaster.segments == 3 and loaded.fingerprint() == model.fingerprint()
    z, actions = torch.randn(2, d), torch.randn(2, 6, a)
    assert torch.equal(loaded.forecaster(z, actions), model.forecaster(z, actions))
    plain = with_forecaster(tiny_world_model(), horizon=6)
    save_world_model(plain, tmp_path / "plain")
    config = json.loads((tmp_path / "plain" / "config.json").read_text())
    assert config.pop("forecast_segments") == 1
    (tmp_path / "plain" / "config.json").write_text(json.dumps(config))
    old = load_world_model(tmp_path / "plain")
    assert old.forecaster.segments == 1 and old.fingerprint() == plain.fingerprint() != model.fingerprint()
