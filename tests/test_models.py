import json

import pytest
import torch

from drift_edge.complexity import count_gflops, count_params
from drift_edge.errors import BadInput
from drift_edge.models import (create_model, is_model, list_models, make_config, model_from_config, register_model,
                               require_model)
from drift_edge.models.backbones import BLOCKS, BackboneSpec, ResNetEncoder

B, H = 6, 32


def test_registry_lists_the_four_in_paper_order():
    assert list_models()[:4] == ["raw-only", "ratio-only", "concat-fusion", "drift"]


def test_duplicate_registration_raises():
    with pytest.raises(ValueError, match="already registered"):
        register_model("drift")(object)


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="raw-only, ratio-only, concat-fusion, drift"):
        create_model("resnet", "tiny")
    with pytest.raises(ValueError, match="edge, paper, tiny"):
        create_model("drift", "huge")


def test_output_shape(arch):
    m = create_model(arch, "tiny").eval()
    for n in (1, 3):
        assert m(torch.rand(n, B, H, H)).shape == (n, 2)


@pytest.mark.parametrize("kind", ["zeros", "dark", "saturated", "one_black_band"])
def test_finite_logits_on_edge_inputs(arch, kind):
    m = create_model(arch, "tiny").eval()
    x = {"zeros": torch.zeros(2, B, H, H),
         "dark": torch.full((2, B, H, H), 1e-7),
         "saturated": torch.ones(2, B, H, H),
         "one_black_band": torch.rand(2, B, H, H)}[kind]
    if kind == "one_black_band":
        x[:, 3] = 0
    with torch.no_grad():
        assert torch.isfinite(m(x)).all()


def test_wrong_band_count_names_shapes(arch):
    m = create_model(arch, "tiny").eval()
    with pytest.raises(ValueError, match=r"expected input \[N, 6, H, W\].*got \[1, 5, 32, 32\]"):
        m(torch.rand(1, 5, H, H))


def test_drift_returns_pooled_diff_descriptor_only_on_request():
    m = create_model("drift", "tiny").eval()
    x = torch.rand(2, B, H, H)
    logits, zd = m(x, return_diff=True)
    assert zd.shape == (2, m.enc_x.out_channels) and (zd >= 0).all()
    torch.testing.assert_close(m(x), logits)


def test_drift_descriptor_is_3d():
    m = create_model("drift", "tiny")
    assert m.head[0].in_features == 3 * m.enc_x.out_channels
    assert create_model("concat-fusion", "tiny").head[0].in_features == 2 * m.enc_x.out_channels


def test_streams_do_not_share_weights():
    m = create_model("drift", "tiny")
    ids_x = {id(p) for p in m.enc_x.parameters()}
    assert not ids_x & {id(p) for p in m.enc_r.parameters()}
    assert m.enc_r.stem[0].in_channels == 30 and m.enc_x.stem[0].in_channels == 6


def test_ratio_pair_override_changes_ratio_stream():
    m = create_model("ratio-only", "tiny", ratio_pairs=[(4, 2), (4, 0)])
    assert m.enc_r.stem[0].in_channels == 2
    assert m.config.ratio_pairs == [(4, 2), (4, 0)]


def test_nir10_sensor_override():
    m = create_model("drift", "tiny", sensor="nir-10").eval()
    assert m.enc_r.stem[0].in_channels == 90
    assert m(torch.rand(1, 10, H, H)).shape == (1, 2)


def test_config_round_trip(arch):
    m = create_model(arch, "tiny", eps=1e-4)
    d = json.loads(json.dumps(m.config.to_dict()))
    m2 = model_from_config(d)
    m2.load_state_dict(m.state_dict())
    x = torch.rand(1, B, H, H)
    torch.testing.assert_close(m.eval()(x), m2.eval()(x))
    assert m2.config.eps == 1e-4


def test_normalization_is_inside_the_graph():
    m = create_model("raw-only", "tiny").eval()
    x = torch.rand(1, B, H, H)
    y0 = m(x)
    m.set_normalization([0.5] * 6, [0.1] * 6)
    assert not torch.allclose(y0, m(x))
    assert m.config.band_mean == [0.5] * 6


@pytest.mark.parametrize("block,layers,expected_d", [("basic", (2, 2, 2, 2), 512),
                                                     ("bottleneck", (3, 4, 6, 3), 2048)])
def test_backbone_out_channels(block, layers, expected_d):
    spec = BackboneSpec(block=block, layers=layers, width=64)
    assert spec.out_channels == expected_d
    enc = ResNetEncoder(6, BackboneSpec(block=block, layers=(1, 1), width=4, stem="small"))
    assert enc(torch.rand(1, 6, 16, 16)).shape[1] == enc.out_channels


def _randomise_batchnorms(module: torch.nn.Module, gen: torch.Generator) -> None:
    """Non-trivial BN weights, biases and running statistics (the last BN of each branch is
    zero-initialised, which would make every residual branch output exactly zero)."""
    for m in module.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            with torch.no_grad():
                m.weight.copy_(torch.rand(m.num_features, generator=gen) + 0.5)
                m.bias.copy_(torch.randn(m.num_features, generator=gen) * 0.5)
                m.running_mean.copy_(torch.randn(m.num_features, generator=gen) * 0.1)
                m.running_var.copy_(torch.rand(m.num_features, generator=gen) + 0.5)


@pytest.mark.parametrize("block,in_ch,planes,stride", [("basic", 8, 8, 1), ("basic", 4, 8, 2),
                                                       ("bottleneck", 16, 4, 1), ("bottleneck", 8, 4, 2)])
def test_residual_block_is_relu_of_shortcut_plus_branch(block, in_ch, planes, stride):
    """Eq. (4) on the real block: H = ReLU(shortcut(x) + f(x)), with f and the shortcut the block's own."""
    gen = torch.Generator().manual_seed(0)
    blk = BLOCKS[block](in_ch, planes, stride).eval()
    _randomise_batchnorms(blk, gen)
    x = torch.randn(2, in_ch, 8, 8, generator=gen)
    with torch.no_grad():
        out = blk(x)
        branch, skip = blk.residual(x), blk.shortcut(x)
    assert isinstance(blk.shortcut, torch.nn.Identity) == (stride == 1 and in_ch == planes * blk.expansion)
    torch.testing.assert_close(out, torch.relu(skip + branch))
    # the check above tells the right block from a wrong one: each of these differs from it
    assert branch.abs().max() > 0.1                                   # the branch contributes
    assert not torch.allclose(out, torch.relu(branch), atol=1e-3)     # a block that dropped the identity
    assert not torch.allclose(out, torch.relu(skip), atol=1e-3)       # a block that dropped the branch
    assert not torch.allclose(out, skip + branch, atol=1e-3)          # a block that forgot the ReLU
    assert (out >= 0).all()


def test_a_fresh_encoder_block_starts_as_relu_of_its_input():
    """The last BN of every residual branch starts at zero (``_init_weights``): a new block is ReLU(x)."""
    enc = ResNetEncoder(6, BackboneSpec(block="basic", layers=(2,), width=6, stem="small")).eval()
    blk = enc.stages[0][1]
    assert torch.count_nonzero(blk.residual[-1].weight) == 0
    x = torch.randn(2, 6, 8, 8)
    with torch.no_grad():
        torch.testing.assert_close(blk(x), torch.relu(x))


def test_class_names_must_match_num_classes():
    with pytest.raises(BadInput, match=r"class_names has 2 name\(s\) \['soil', 'oil'\] but num_classes is 3"):
        make_config("drift", "tiny", num_classes=3)
    cfg = make_config("drift", "tiny", num_classes=3, class_names=["soil", "oil", "water"])
    assert cfg.class_names == ["soil", "oil", "water"]
    assert create_model("raw-only", "tiny", num_classes=3, class_names=["a", "b", "c"]).head[-1].out_features == 3


def test_is_model_and_require_model():
    assert all(is_model(a) for a in list_models()) and not is_model("resnet")
    with pytest.raises(BadInput, match="unknown architecture 'resnet'"):
        require_model("resnet")


@pytest.mark.parametrize("arch,published", [("raw-only", 24.6e6), ("ratio-only", 24.6e6), ("drift", 48.67e6)])
def test_paper_preset_params_within_2_percent(arch, published):
    n = count_params(create_model(arch, "paper"))
    assert abs(n - published) / published < 0.02, n


def test_paper_gflops_match_resnet50_scale():
    # fvcore at 224x224: ResNet-50-style encoder ~4.2 GFLOPs on 6 bands (published 4.1-4.2)
    g = count_gflops(create_model("raw-only", "paper"), make_config("raw-only", "paper").input_shape)
    assert 4.0 < g < 4.4


def test_bad_config_values():
    with pytest.raises(ValueError, match="input_size"):
        create_model("drift", "tiny", input_size=(4, 4))
    with pytest.raises(ValueError, match="diff_groups"):
        create_model("drift", "tiny", diff_groups="sparse")
    with pytest.raises(ValueError, match="num_classes"):
        create_model("drift", "tiny", num_classes=1)
