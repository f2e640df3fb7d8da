"""Model registry, builders, weights loading, attention, UNET freezing and export."""

from __future__ import annotations

import urllib.request
import warnings
from pathlib import Path

import pytest
import torch
from torch import nn
from torchvision import models as tvm

from walkintent.errors import ConfigError
from walkintent.models import (
    BackboneClassifier,
    ChannelAttention,
    UNet,
    UNetClassifier,
    adapt_input_conv,
    get_model,
    imagenet_cache_file,
    list_models,
    load_encoder_from_unet,
    register_model,
)
from walkintent.models import registry as registry_module

# The public classifier names, written out: a builder that vanished from the registry and from
# backbones.__all__ together must fail here.
CLASSIFIERS = [
    "mobilenet_v3_small",
    "mobilenet_v3_small_ca",
    "resnet18",
    "resnet18_ca",
    "resnet50",
    "resnet50_ca",
    "unet_classifier",
    "vgg16_bn",
]
SMALL = {"unet": {"base_width": 8}, "unet_classifier": {"base_width": 8}}


def build(name: str, **kwargs: object) -> nn.Module:
    return get_model(name, **{**SMALL.get(name, {}), **kwargs})


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


@pytest.fixture
def no_network(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """An empty torch hub dir and every download path booby-trapped."""

    def boom(*args: object, **kwargs: object) -> None:
        raise AssertionError("tried to use the network")

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "torch" / "hub"))
    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", boom)
    monkeypatch.setattr(torch.hub, "download_url_to_file", boom)
    monkeypatch.setattr(urllib.request, "urlopen", boom)
    return tmp_path / "torch" / "hub" / "checkpoints"


# --- registry -------------------------------------------------------------------------------


def test_all_expected_names_registered() -> None:
    assert set(CLASSIFIERS) | {"unet"} <= set(list_models())
    assert list_models() == sorted(list_models())


@pytest.mark.parametrize("in_channels", [3, 1])
@pytest.mark.parametrize("name", CLASSIFIERS)
def test_classifier_output_shape(name: str, in_channels: int) -> None:
    model = build(name, in_channels=in_channels).eval()
    with torch.no_grad():
        out = model(torch.rand(2, in_channels, 32, 32))
    assert out.shape == (2, 4)
    assert isinstance(model.cam_layer, nn.Module)


@pytest.mark.parametrize("in_channels", [3, 1])
def test_unet_output_shape(in_channels: int) -> None:
    model = build("unet", in_channels=in_channels).eval()
    with torch.no_grad():
        out = model(torch.rand(2, in_channels, 48, 64))
    assert out.shape == (2, 1, 48, 64)


def test_unet_rejects_sizes_not_multiple_of_16() -> None:
    with pytest.raises(ValueError, match="multiples of 16"):
        build("unet")(torch.rand(1, 3, 40, 32))


def test_num_classes_option() -> None:
    assert build("resnet18", num_classes=7).eval()(torch.rand(1, 3, 32, 32)).shape == (1, 7)


def test_duplicate_registration_refused() -> None:
    with pytest.raises(ValueError, match="already registered"):
        register_model("resnet50")(lambda **kw: nn.Identity())


def test_register_and_get_new_model(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(registry_module, "_MODELS", dict(registry_module._MODELS))

    @register_model()
    def tiny(num_classes: int = 4, in_channels: int = 3, weights: str = "none") -> nn.Module:
        return nn.Linear(in_channels, num_classes)

    # None arguments are dropped so the builder's defaults stay in force
    assert get_model("tiny", num_classes=None).out_features == 4
    assert "tiny" in list_models()


def test_unknown_name_lists_known_names() -> None:
    with pytest.raises(ConfigError) as err:
        get_model("resnet51")
    message = str(err.value)
    assert "resnet51" in message and "\n" not in message
    for name in list_models():
        assert name in message


# --- architecture details ---------------------------------------------------------------------


def test_vgg_last_activation_is_tanh() -> None:
    model = build("vgg16_bn")
    convs = [i for i, m in enumerate(model.features) if isinstance(m, nn.Conv2d)]
    after_last = list(model.features)[convs[-1] + 1 :]
    activations = [m for m in after_last if not isinstance(m, nn.BatchNorm2d | nn.MaxPool2d)]
    assert len(activations) == 1 and isinstance(activations[0], nn.Tanh)
    assert sum(isinstance(m, nn.ReLU) for m in model.features) == 12  # the 12 other convs
    assert not any(isinstance(m, nn.Linear) for m in model.features.modules())
    assert model.cam_layer is activations[0]


def test_resnet50_ca_attention_matches_manual_computation() -> None:
    model = build("resnet50_ca", reduction=16).eval()
    attn = model.attention
    assert isinstance(attn, ChannelAttention)
    assert attn.fc1.in_channels == 2048 and attn.fc1.out_channels == 128
    assert model.cam_layer is attn
    # hand-set block: fc1 averages channel groups, fc2 maps back with known weights
    with torch.no_grad():
        attn.fc1.weight.copy_(torch.linspace(-1, 1, 128 * 2048).reshape(128, 2048, 1, 1))
        attn.fc1.bias.fill_(0.1)
        attn.fc2.weight.copy_(torch.linspace(1, -1, 2048 * 128).reshape(2048, 128, 1, 1))
        attn.fc2.bias.fill_(-0.2)
    x = torch.rand(2, 2048, 2, 2)
    z = x.mean(dim=(2, 3))  # [B, C]
    h = torch.relu(z @ attn.fc1.weight[:, :, 0, 0].T + 0.1)
    w = torch.sigmoid(h @ attn.fc2.weight[:, :, 0, 0].T - 0.2)
    expected = x * w[:, :, None, None]
    torch.testing.assert_close(attn(x), expected)
    # and the network applies it after layer4, before pooling
    inp = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        feats = model.features(inp)
        torch.testing.assert_close(model.forward_features(inp), attn(feats))
        logits = model.fc(attn(feats).mean(dim=(2, 3)))
        torch.testing.assert_close(model(inp), logits)


def test_attention_is_an_option_not_a_copy() -> None:
    plain, ca = build("resnet18"), build("resnet18_ca")
    assert isinstance(plain.attention, nn.Identity)
    extra = set(ca.state_dict()) - set(plain.state_dict())
    assert extra and all(k.startswith("attention.") for k in extra)
    assert set(plain.state_dict()) <= set(ca.state_dict())
    assert isinstance(build("vgg16_bn", attention=True).attention, ChannelAttention)


def test_cam_layers() -> None:
    r = build("resnet50")
    assert r.cam_layer is r.features.layer4
    u = build("unet_classifier")
    assert u.cam_layer is u.blocks[-1]


def test_unet_he_normal_init() -> None:
    model = UNet(base_width=32)
    conv = model.encoder.stages[2].block[0].conv  # 64 -> 128, fan_in = 64 * 9
    expected_std = (2.0 / (64 * 9)) ** 0.5
    assert conv.weight.std().item() == pytest.approx(expected_std, rel=0.05)


# --- UNET classifier: freezing and encoder loading ---------------------------------------------


def _frozen_flags(model: UNetClassifier) -> list[bool]:
    """Per Keras layer of the encoder: every parameter frozen (True for weightless entries)."""
    return [module is None or all(not p.requires_grad for p in module.parameters())
            for _, module in model.encoder.keras_layers()]  # fmt: skip


def _encoder_convs(model: UNetClassifier) -> list[nn.Conv2d]:
    return [m for m in model.encoder.modules() if isinstance(m, nn.Conv2d)]


KERAS_UNET_LAYERS = [  # the common Keras UNET's model.layers up to the bottleneck
    "input", "conv1_1", "conv1_2", "pool1", "conv2_1", "conv2_2", "pool2", "conv3_1",
    "conv3_2", "pool3", "conv4_1", "conv4_2", "drop4", "pool4", "conv5_1", "conv5_2", "drop5",
]  # fmt: skip


def test_keras_layer_list_and_default_freeze_the_whole_encoder() -> None:
    model = build("unet_classifier")
    units = model.encoder.keras_layers()
    assert [name for name, _ in units] == KERAS_UNET_LAYERS
    assert model.frozen_layers == 16
    # the first 16 Keras layers hold all 10 encoder convolutions (and their batch norms)
    convs = _encoder_convs(model)
    assert len(convs) == 10
    assert all(not p.requires_grad for c in convs for p in c.parameters())
    assert all(not p.requires_grad for p in model.encoder.parameters())
    assert all(p.requires_grad for p in model.blocks.parameters())
    assert all(p.requires_grad for p in model.fc.parameters())
    # without batch norm (the paper's UNET), the same names and the same default
    plain = build("unet_classifier", batch_norm=False)
    assert [n for n, _ in plain.encoder.keras_layers()] == KERAS_UNET_LAYERS
    assert all(not p.requires_grad for p in plain.encoder.parameters())


def test_seven_keras_layers_freeze_exactly_levels_one_and_two() -> None:
    model = build("unet_classifier", frozen_layers=7)  # input, conv1 x2, pool1, conv2 x2, pool2
    stages = model.encoder.stages
    for level in (stages[0], stages[1]):
        assert all(not p.requires_grad for p in level.parameters())
    for level in stages[2:]:
        assert all(p.requires_grad for p in level.parameters())
    frozen = [c for c in _encoder_convs(model) if not c.weight.requires_grad]
    width = model.encoder.widths[0]
    assert [c.out_channels for c in frozen] == [width, width, 2 * width, 2 * width]


@pytest.mark.parametrize("n", [0, 1, 5, 7, 16, 17, -1])
def test_frozen_layers_configurable(n: int) -> None:
    model = build("unet_classifier", frozen_layers=n)
    flags = _frozen_flags(model)
    expected_n = len(flags) if n == -1 else n
    for i, (_, module) in enumerate(model.encoder.keras_layers()):
        if module is not None and any(True for _ in module.parameters()):
            assert flags[i] == (i < expected_n)
    trainable_convs = sum(c.weight.requires_grad for c in _encoder_convs(model))
    frozen_units = KERAS_UNET_LAYERS[:expected_n]
    assert trainable_convs == 10 - sum(name.startswith("conv") for name in frozen_units)


def test_frozen_layers_out_of_range() -> None:
    with pytest.raises(ConfigError, match="frozen_layers"):
        build("unet_classifier", frozen_layers=18)
    with pytest.raises(ConfigError, match="frozen_layers"):
        build("unet_classifier", frozen_layers=-2)


def test_frozen_batchnorm_stays_in_eval_mode() -> None:
    model = build("unet_classifier", frozen_layers=7)  # levels 1-2: 4 conv blocks
    model.train()
    assert model.training
    frozen = [m for s in model.encoder.stages[:2] for m in s.modules()
              if isinstance(m, nn.BatchNorm2d)]  # fmt: skip
    free = [m for s in model.encoder.stages[2:] for m in s.modules()
            if isinstance(m, nn.BatchNorm2d)]  # fmt: skip
    assert len(frozen) == 4 and all(not m.training for m in frozen)
    assert all(m.training for m in free)
    assert sum(isinstance(m, nn.BatchNorm2d) and not m.training for m in model.modules()) == 4
    before = [m.running_mean.clone() for m in frozen]
    model(torch.rand(2, 3, 32, 32))
    for b, m in zip(before, frozen, strict=True):
        torch.testing.assert_close(m.running_mean, b)
    assert not torch.equal(free[0].running_mean, torch.zeros_like(free[0].running_mean))
    model.eval()
    assert all(not m.training for m in model.modules())
    model.freeze_layers(0)
    model.train()
    assert all(m.training for m in model.modules())
    whole = build("unet_classifier").train()  # the default: every encoder BN stays in eval
    assert all(not m.training for m in whole.encoder.modules() if isinstance(m, nn.BatchNorm2d))
    assert all(m.training for m in whole.blocks.modules())


def test_load_encoder_from_unet_copies_exactly() -> None:
    unet = build("unet")
    classifier = build("unet_classifier")
    load_encoder_from_unet(classifier, unet.state_dict())
    for key, value in unet.encoder.state_dict().items():
        assert torch.equal(classifier.encoder.state_dict()[key], value), key
    assert classifier.frozen_layers == 16
    # a module works too, and the decoder is not needed
    other = build("unet")
    load_encoder_from_unet(classifier, other)
    assert torch.equal(
        classifier.encoder.stages[0][0].conv.weight, other.encoder.stages[0][0].conv.weight
    )


def test_load_encoder_mismatch_is_clear() -> None:
    classifier = build("unet_classifier")
    with pytest.raises(ConfigError, match="shape mismatch"):
        load_encoder_from_unet(classifier, get_model("unet", base_width=16).state_dict())
    with pytest.raises(ConfigError, match="encoder"):
        load_encoder_from_unet(classifier, build("resnet18").state_dict())


def test_unet_weights_option(tmp_path: Path) -> None:
    unet = build("unet")
    path = tmp_path / "unet.pt"
    torch.save(unet.state_dict(), path)
    classifier = build("unet_classifier", unet_weights=path)
    torch.testing.assert_close(classifier.encoder.state_dict(), unet.encoder.state_dict())


# --- weights ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["resnet50", "vgg16_bn", "mobilenet_v3_small"])
def test_imagenet_without_cache_is_one_clear_line(name: str, no_network: Path) -> None:
    with pytest.raises(ConfigError) as err:
        build(name, weights="imagenet")
    message = str(err.value)
    assert "\n" not in message
    expected_file = {
        "resnet50": "resnet50-0676ba61.pth",
        "vgg16_bn": "vgg16_bn-6c64b313.pth",
        "mobilenet_v3_small": "mobilenet_v3_small-047dcff4.pth",
    }[name]
    assert expected_file in message
    assert str(no_network) in message


def test_imagenet_from_cache_and_first_conv_adaptation(no_network: Path) -> None:
    reference = tvm.resnet18(weights=None)
    target = imagenet_cache_file(tvm.ResNet18_Weights.IMAGENET1K_V1)
    assert target.parent == no_network
    target.parent.mkdir(parents=True)
    torch.save(reference.state_dict(), target)
    rgb = build("resnet18", weights="imagenet")
    torch.testing.assert_close(
        rgb.features.layer3[0].conv1.weight, reference.layer3[0].conv1.weight
    )
    torch.testing.assert_close(rgb.features.conv1.weight, reference.conv1.weight)
    grey = build("resnet18", in_channels=1, weights="imagenet")
    torch.testing.assert_close(
        grey.features.conv1.weight, reference.conv1.weight.sum(dim=1, keepdim=True)
    )
    five = build("resnet18", in_channels=5, weights="imagenet")
    assert five.features.conv1.weight.shape[1] == 5
    assert five.eval()(torch.rand(1, 5, 32, 32)).shape == (1, 4)
    assert rgb.fc.out_features == 4  # the head is new


def test_imagenet_for_unet_refused() -> None:
    with pytest.raises(ConfigError, match="no ImageNet weights"):
        build("unet", weights="imagenet")


def test_adapt_input_conv_keeps_magnitude() -> None:
    w = torch.randn(8, 3, 3, 3)
    six = adapt_input_conv(w, 6)
    torch.testing.assert_close(six[:, :3] * 2, w)
    x = torch.rand(1, 3, 5, 5)
    doubled = torch.cat([x, x], dim=1)
    torch.testing.assert_close(nn.functional.conv2d(doubled, six), nn.functional.conv2d(x, w))


@pytest.mark.parametrize("name", ["resnet18_ca", "unet_classifier", "unet"])
def test_state_dict_path_round_trip(name: str, tmp_path: Path) -> None:
    model = build(name).eval()
    path = tmp_path / f"{name}.pt"
    torch.save(model.state_dict(), path)
    again = build(name, weights=str(path)).eval()
    x = torch.rand(2, 3, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(again(x), model(x))


def test_state_dict_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        build("resnet18", weights=tmp_path / "nope.pt")


def test_state_dict_mismatched_keys(tmp_path: Path) -> None:
    path = tmp_path / "r18.pt"
    torch.save(build("resnet18").state_dict(), path)
    with pytest.raises(ConfigError) as err:
        build("resnet18_ca", weights=path)
    assert "missing" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="shape mismatch"):
        build("resnet18", num_classes=3, weights=path)


def test_state_dict_not_a_state_dict(tmp_path: Path) -> None:
    path = tmp_path / "junk.pt"
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(ConfigError, match="cannot be read"):
        build("resnet18", weights=path)


# --- export -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", CLASSIFIERS + ["unet"])
def test_torchscript_trace_and_script(name: str) -> None:
    model = build(name).eval()
    x = torch.rand(2, 3, 32, 32)
    with torch.no_grad():
        expected = model(x)
        with warnings.catch_warnings():  # TorchScript is deprecated in torch >= 2.11, still works
            warnings.simplefilter("ignore")
            traced = torch.jit.trace(model, x)
            scripted = torch.jit.script(model)
        torch.testing.assert_close(traced(x), expected)
        torch.testing.assert_close(scripted(x), expected)


def test_intent_classifier_is_shared() -> None:
    for name in CLASSIFIERS:
        if name != "unet_classifier":
            assert isinstance(build(name), BackboneClassifier)
    assert isinstance(build("unet_classifier"), UNetClassifier)


def test_torch_home_alone_moves_the_cache(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    path = imagenet_cache_file(tvm.ResNet50_Weights.IMAGENET1K_V1)
    assert path == tmp_path / "hub" / "checkpoints" / "resnet50-0676ba61.pth"
    with pytest.raises(ConfigError, match=str(path.parent)):
        build("resnet50", weights="imagenet")


def test_deepcopy_keeps_frozen_batchnorm_in_eval() -> None:
    import copy

    model = copy.deepcopy(build("unet_classifier")).train()
    bns = [m for m in model.encoder.modules() if isinstance(m, nn.BatchNorm2d)]
    assert bns and all(not m.training for m in bns)
    assert all(any(m is b for m in model.modules()) for b in model._frozen_bn)
