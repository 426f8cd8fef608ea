import pytest
import torch
from torch import nn

from flona.networks import (ConditionalUnet1D, ContextFusion, FloorPlanEncoder, ImageEncoder, MLPHead,
                            ObservationEncoder, batch_to_group_norm, masked_mean)
from flona.networks.modes import evaluation_mode

TINY = "mobilenetv3_small_050"


@pytest.mark.parametrize("name", [TINY, "resnet10t"])
def test_group_norm_replaces_every_batch_norm(name):
    enc = ImageEncoder(name, d_model=32, norm="group")
    assert not any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in enc.modules())
    assert all(m.num_groups == 8 for m in enc.modules() if isinstance(m, nn.GroupNorm))
    assert enc(torch.randn(2, 3, 32, 32)).shape == (2, 32)


def test_batch_to_group_norm_keeps_activation():
    model = nn.Sequential(nn.Conv2d(3, 12, 1), nn.BatchNorm2d(12))
    batch_to_group_norm(model, groups=8)
    assert isinstance(model[1], nn.GroupNorm) and model[1].num_groups == 4  # gcd(12, 8)


def test_channels_last_matches_channels_first():
    plain = ImageEncoder(TINY, d_model=16).eval()
    fast = ImageEncoder(TINY, d_model=16, channels_last=True).eval()
    fast.load_state_dict(plain.state_dict())
    x = torch.randn(3, 3, 32, 32)
    torch.testing.assert_close(fast(x), plain(x), atol=1e-5, rtol=1e-4)


def test_image_encoder_rejects_bad_input():
    with pytest.raises(ValueError, match="norm"):
        ImageEncoder(TINY, norm="layer")
    with pytest.raises(ValueError, match=r"\(N, 3, S, S\)"):
        ImageEncoder(TINY, d_model=8)(torch.randn(2, 6, 32, 32))


def test_observation_encoder_shares_weights_over_frames():
    enc = ObservationEncoder(name=TINY, d_model=24).eval()
    frames = torch.randn(2, 4, 3, 32, 32)
    tokens = enc(frames)
    assert tokens.shape == (2, 4, 24)
    torch.testing.assert_close(tokens[1, 2], enc.encoder(frames[1, 2:3])[0], atol=1e-5, rtol=1e-4)
    with pytest.raises(ValueError, match="B, T, 3, S, S"):
        enc(torch.randn(2, 3, 32, 32))


@pytest.mark.parametrize("mode, chans", [("plan", 3), ("rgb_and_plan", 6)])
def test_floor_plan_encoder_inputs(mode, chans):
    enc = FloorPlanEncoder(mode, name=TINY, d_model=16)
    assert enc.encoder.in_chans == chans
    assert enc(torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32)).shape == (2, 16)


def test_floor_plan_encoder_rejects_unknown_input():
    with pytest.raises(ValueError, match="floor_plan_input"):
        FloorPlanEncoder("plan_only", name=TINY)


@pytest.mark.parametrize("positional", ["sinusoidal", "learned"])
def test_fusion_masked_token_has_no_influence(positional):
    fusion = ContextFusion(d_model=32, num_layers=2, num_heads=4, dropout=0.0, positional=positional).eval()
    tokens = torch.randn(3, 5, 32)
    mask = torch.zeros(3, 5, dtype=torch.bool)
    mask[:, -1] = True
    out = fusion(tokens, mask)
    assert out.shape == (3, 32)
    changed = tokens.clone()
    changed[:, -1] = torch.randn(3, 32) * 10
    torch.testing.assert_close(fusion(changed, mask), out)
    assert not torch.allclose(fusion(changed), fusion(tokens))


def test_fusion_rejects_bad_mask_and_masked_mean():
    fusion = ContextFusion(d_model=16, num_layers=1, num_heads=2)
    with pytest.raises(ValueError, match="padding mask"):
        fusion(torch.randn(2, 5, 16), torch.zeros(2, 4, dtype=torch.bool))
    tokens = torch.tensor([[[1.0], [3.0], [100.0]]])
    assert masked_mean(tokens, torch.tensor([[False, False, True]])).item() == 2.0
    with pytest.raises(ValueError, match="tokens"):
        ContextFusion(d_model=16, num_layers=1, num_heads=2, max_tokens=4)(torch.randn(1, 5, 16))


def test_unet_shapes_and_size():
    unet = ConditionalUnet1D(action_dim=2, cond_dim=256)
    assert 3.8e6 < sum(p.numel() for p in unet.parameters()) < 3.9e6  # the authors' U-Net: about 3.85 M
    out = unet(torch.randn(3, 32, 2), torch.tensor([0, 4, 9]), torch.randn(3, 256))
    assert out.shape == (3, 32, 2)
    assert unet(torch.randn(3, 8, 2), 5, torch.randn(3, 256)).shape == (3, 8, 2)


def test_unet_film_scale_and_condition_matters():
    unet = ConditionalUnet1D(cond_dim=8, step_embed_dim=16, down_dims=[16, 32], film_scale=True).eval()
    x = torch.randn(2, 8, 2)
    a, b = unet(x, 1, torch.zeros(2, 8)), unet(x, 1, torch.ones(2, 8))
    assert a.shape == (2, 8, 2) and not torch.allclose(a, b)


def test_unet_rejects_bad_input():
    unet = ConditionalUnet1D(cond_dim=8, step_embed_dim=16, down_dims=[16, 32, 64])
    with pytest.raises(ValueError, match="divisible by 4"):
        unet(torch.randn(2, 30, 2), 1, torch.randn(2, 8))
    with pytest.raises(ValueError, match="condition"):
        unet(torch.randn(2, 32, 2), 1, torch.randn(2, 9))
    with pytest.raises(ValueError, match="sample"):
        unet(torch.randn(2, 32, 3), 1, torch.randn(2, 8))


def test_mlp_head():
    head = MLPHead(32, 4, (16, 8))
    assert head(torch.randn(5, 32)).shape == (5, 4)
    assert isinstance(head.net[-1], nn.Linear)
    with pytest.raises(ValueError, match=r"\(B, 32\)"):
        head(torch.randn(5, 31))


@pytest.mark.parametrize("inference", [True, False])
def test_evaluation_mode_switches_only_a_training_module_and_restores_it(inference):
    net = nn.Sequential(nn.Linear(2, 2), nn.Dropout(0.5)).train()
    x = torch.ones(1, 2)
    with evaluation_mode(net, inference=inference) as inner:
        assert inner is net and not net.training and not net[1].training
        y = net(x)
        assert not y.requires_grad and torch.equal(y, net(x))  # no dropout, no graph
    assert net.training and net[1].training
    with pytest.raises(RuntimeError, match="inside"), evaluation_mode(net, inference=inference):
        raise RuntimeError("inside")
    assert net.training  # restored when the block raises
    net.eval()
    net.train = lambda mode=True: pytest.fail("an eval-mode module must not be switched")  # noqa: ARG005
    with evaluation_mode(net, inference=inference):
        assert not net.training
