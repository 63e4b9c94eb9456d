import torch

from drift_edge.explain import false_colour, gradcam
from drift_edge.models import create_model


def test_gradcam_maps_have_input_size_and_are_non_negative(arch):
    model = create_model(arch, "tiny")
    x = torch.rand(3, 6, 32, 32)
    res = gradcam(model, x)
    expected = {"raw-only": {"raw stream"}, "ratio-only": {"ratio stream"},
                "concat-fusion": {"raw stream", "ratio stream"},
                "drift": {"raw stream", "ratio stream", "differential branch"}}[arch]
    assert set(res["maps"]) == expected
    for cam in res["maps"].values():
        assert cam.shape == (3, 32, 32)
        assert (cam >= 0).all() and cam.max() <= 1.0 + 1e-6
    assert res["class_idx"].tolist() == res["logits"].argmax(1).tolist()


def test_gradcam_matches_equations_9_and_10():
    model = create_model("drift", "tiny").eval()
    x = torch.rand(2, 6, 32, 32)
    res = gradcam(model, x, class_idx=1)
    # recompute by hand for the differential branch
    feats = {}
    h = model.diff.register_forward_hook(lambda m, i, o: feats.setdefault("a", o))
    logits = model(x)
    h.remove()
    a = feats["a"]
    grad = torch.autograd.grad(logits[:, 1].sum(), a)[0]
    alpha = grad.mean(dim=(2, 3), keepdim=True)
    cam = torch.relu((alpha * a).sum(1, keepdim=True))
    cam = torch.nn.functional.interpolate(cam, size=(32, 32), mode="bilinear", align_corners=False)[:, 0]
    cam = cam / cam.flatten(1).max(1).values.clamp_min(1e-12).view(-1, 1, 1)
    torch.testing.assert_close(res["maps"]["differential branch"], cam.detach())
    assert res["class_idx"].tolist() == [1, 1]


def test_false_colour_uses_nir_red_green():
    x = torch.zeros(1, 6, 4, 4)
    x[:, 4] = torch.linspace(0, 1, 16).view(4, 4)  # nir -> R channel
    rgb = false_colour(x, ["blue", "green", "red", "red_edge", "nir", "panchromatic"])
    assert rgb.shape == (1, 4, 4, 3)
    assert rgb[..., 0].max() == 1.0 and rgb[..., 1].max() == 0.0
