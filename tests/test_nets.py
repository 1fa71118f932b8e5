"""The networks (vprscale.deep.nets.alexnet) and Caffe preprocessing
(vprscale.deep.nets.preprocess)."""

import math

import numpy as np
import pytest
import torch

from vprscale.deep.nets import (
    CAFFE_MEAN_BGR,
    NETWORKS,
    PAPER_LAYER_NAME,
    build_network,
    check_checkpoint_fits,
    extract_features,
    network_layers,
    network_mean,
    preprocess,
    preprocess_batch,
    train_transform,
    val_transform,
)
from vprscale.deep.nets.alexnet import FC, AlexNetStyle, Conv, Pool, ReLU

_CACHE: dict = {}


def net(name: str, input_size: int = 227, num_classes: int | None = None):
    """Networks are slow-ish to initialise (60M parameters): build each once per session."""
    key = (name, input_size, num_classes)
    if key not in _CACHE:
        torch.manual_seed(0)
        _CACHE[key] = build_network(name, num_classes=num_classes, input_size=input_size).eval()
    return _CACHE[key]


def layer_shapes(model, x) -> dict[str, tuple[int, ...]]:
    shapes = {}
    with torch.no_grad():
        for name, module in model.named_children():
            x = module(x)
            shapes[name] = tuple(x.shape[1:])
    return shapes


# ---- architecture -------------------------------------------------------------------------------
CONV6_227 = {
    "conv1": (96, 55, 55),
    "pool1": (96, 27, 27),
    "norm1": (96, 27, 27),
    "conv2": (256, 27, 27),
    "pool2": (256, 13, 13),
    "norm2": (256, 13, 13),
    "conv3": (384, 13, 13),
    "conv4": (384, 13, 13),
    "conv5": (256, 13, 13),
    "conv6": (256, 13, 13),
    "pool6": (256, 6, 6),
    "flatten": (9216,),
    "fc7": (4096,),
    "drop7": (4096,),
}
FC6_227 = {
    **{k: v for k, v in CONV6_227.items() if k not in ("conv6", "pool6", "fc7", "drop7")},
    "pool5": (256, 6, 6),
    "fc6": (4096,),
    "fc7": (4096,),
}


@pytest.mark.parametrize(
    "name, expected, classes",
    [
        ("amosnet", CONV6_227, 2543),
        ("hybridnet", CONV6_227, 2543),
        ("caffenet", FC6_227, 1000),
        ("placenet", FC6_227, 205),
    ],
)
def test_shapes_through_every_layer_at_227(name, expected, classes):
    model = net(name)
    shapes = layer_shapes(model, torch.randn(2, 3, 227, 227))
    for layer, shape in expected.items():
        assert shapes[layer] == shape, layer
    assert shapes["fc8"] == (classes,)
    assert model.conf == {
        "name": name,
        "num_classes": classes,
        "input_size": 227,
        "input_scale": 1.0,
    }
    order = [n for n, _ in model.named_children()]
    # Caffe's order: pool before LRN, and ReLU right after each conv/fc
    assert order[:8] == ["conv1", "relu1", "pool1", "norm1", "conv2", "relu2", "pool2", "norm2"]
    if name in ("amosnet", "hybridnet"):
        assert "fc6" not in order and order.index("relu6") == order.index("conv6") + 1
    else:
        assert "conv6" not in order and order.index("drop6") == order.index("relu6") + 1


def _caffe_conv(n, k, s=1, p=0):
    return (n + 2 * p - k) // s + 1


def _caffe_pool(n, k=3, s=2):
    out = math.ceil((n - k) / s) + 1  # Caffe rounds pooled sizes up
    return out - 1 if (out - 1) * s >= n else out


def test_smaller_input_size_follows_caffe_ceil_pooling():
    # 119 is a size where rounding matters: floor pooling would give 13, 6, 2
    s1 = _caffe_conv(119, 11, 4)
    p1 = _caffe_pool(s1)
    p2 = _caffe_pool(p1)
    p6 = _caffe_pool(p2)
    assert (s1, p1, p2, p6) == (28, 14, 7, 3)
    model = net("amosnet", input_size=119, num_classes=7)
    shapes = layer_shapes(model, torch.randn(2, 3, 119, 119))
    assert shapes["conv1"] == (96, 28, 28)
    assert shapes["pool1"] == (96, 14, 14)
    assert shapes["pool2"] == (256, 7, 7)
    assert shapes["conv6"] == (256, 7, 7)
    assert shapes["pool6"] == (256, 3, 3)
    assert model.fc7.in_features == 256 * 3 * 3
    assert shapes["fc8"] == (7,)
    assert model.conf == {
        "name": "amosnet",
        "num_classes": 7,
        "input_size": 119,
        "input_scale": 1.0,
    }
    small = build_network("caffenet", num_classes=3, input_size=67)
    assert small.fc6.in_features == 256  # 67 -> 15 -> 7 -> 3 -> 1
    with pytest.raises(ValueError, match="input_size 8 is too small"):
        build_network("caffenet", num_classes=3, input_size=8)


def test_parameter_counts_of_the_prototxts():
    # (out * in/group * kh * kw + out) per layer, from the prototxts' num_output/group/kernel
    expected_common = {
        "conv1": 96 * 3 * 11 * 11 + 96,  # 34,944
        "conv2": 256 * 48 * 5 * 5 + 256,  # group 2: 307,456
        "conv3": 384 * 256 * 3 * 3 + 384,  # no group: 885,120
        "conv4": 384 * 192 * 3 * 3 + 384,  # group 2: 663,936
        "conv5": 256 * 192 * 3 * 3 + 256,  # group 2: 442,624
    }
    amos = net("amosnet")
    caffe = net("caffenet")

    def count(model, layer):
        return sum(p.numel() for p in getattr(model, layer).parameters())

    for layer, n in expected_common.items():
        assert count(amos, layer) == n == count(caffe, layer), layer
    assert count(amos, "conv2") == 307_456 and count(amos, "conv4") == 663_936
    assert count(amos, "conv6") == 256 * 128 * 3 * 3 + 256 == 295_168
    assert count(amos, "fc7") == 4096 * 9216 + 4096
    assert count(amos, "fc8") == 2543 * 4096 + 2543
    assert count(caffe, "fc6") == 4096 * 9216 + 4096 == 37_752_832
    assert count(caffe, "fc7") == 4096 * 4096 + 4096
    assert count(caffe, "fc8") == 1000 * 4096 + 1000
    assert sum(p.numel() for p in caffe.parameters()) == 60_965_224  # BVLC CaffeNet's count
    assert amos.conv2.groups == 2 and amos.conv3.groups == 1 and amos.conv6.groups == 2


def _caffe_lrn(x: np.ndarray, size=5, alpha=1e-4, beta=0.75, k=1.0) -> np.ndarray:
    """Caffe's LRNLayer ACROSS_CHANNELS, written as its formula: loops over every element."""
    n, c, h, w = x.shape
    out = np.empty_like(x)
    pre = (size - 1) // 2
    for i in range(n):
        for ch in range(c):
            lo, hi = max(0, ch - pre), min(c, ch + size - pre)
            for y in range(h):
                for z in range(w):
                    sq = sum(float(x[i, j, y, z]) ** 2 for j in range(lo, hi))
                    out[i, ch, y, z] = x[i, ch, y, z] / (k + alpha / size * sq) ** beta
    return out


def test_lrn_is_caffes_formula():
    rng = np.random.default_rng(0)
    x = (rng.standard_normal((2, 7, 3, 4)) * 60).astype(np.float32)  # 0-255 scale activations
    lrn = net("amosnet").norm1
    assert isinstance(lrn, torch.nn.LocalResponseNorm)
    got = lrn(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(got, _caffe_lrn(x), rtol=1e-5, atol=1e-5)
    assert not np.allclose(got, x, rtol=1e-3)  # alpha is large enough here to matter


def test_channels_last_equals_default_format():
    model = net("amosnet", input_size=119, num_classes=5)
    x = torch.randn(2, 3, 119, 119) * 50
    with torch.no_grad():
        ref = model(x)
        feats_ref = extract_features(model, x, ["norm1", "conv5", "fc7"])
        cl = model.to(memory_format=torch.channels_last)
        try:
            xc = x.contiguous(memory_format=torch.channels_last)
            got = cl(xc)
            feats = extract_features(cl, xc, ["norm1", "conv5", "fc7"])
            mid = cl.norm1(cl.pool1(cl.relu1(cl.conv1(xc))))
            assert mid.is_contiguous(memory_format=torch.channels_last)  # LRN keeps the format
        finally:
            model.to(memory_format=torch.contiguous_format)
    torch.testing.assert_close(got, ref, rtol=1e-4, atol=1e-4)
    for layer in feats:
        assert feats[layer].is_contiguous()
        torch.testing.assert_close(feats[layer], feats_ref[layer], rtol=1e-4, atol=1e-4)


def test_dropout_only_in_train_mode():
    model = build_network("caffenet", num_classes=4, input_size=67)
    x = torch.randn(2, 3, 67, 67) * 50  # fc6, fc7 and both dropouts on 256 inputs
    model.eval()
    with torch.no_grad():
        assert torch.equal(model(x), model(x))
        model.train()
        torch.manual_seed(1)
        a = model(x)
        torch.manual_seed(2)
        b = model(x)
    assert not torch.allclose(a, b)


def test_caffe_and_kaiming_init():
    model = net("caffenet")
    assert model.conv3.weight.std().item() == pytest.approx(0.01, rel=0.02)
    assert model.fc6.weight.std().item() == pytest.approx(0.005, rel=0.02)
    assert model.fc8.weight.std().item() == pytest.approx(0.01, rel=0.02)
    biases = {n: float(getattr(model, n).bias.detach().unique()) for n in model.param_layers()}
    assert biases == {
        "conv1": 0.0,
        "conv2": 1.0,
        "conv3": 0.0,
        "conv4": 1.0,
        "conv5": 1.0,
        "fc6": 1.0,
        "fc7": 1.0,
        "fc8": 0.0,
    }
    amos = net("amosnet")
    assert float(amos.conv6.bias.detach().unique()) == 1.0
    assert float(amos.fc8.bias.detach().unique()) == 0.0
    assert amos.lr_mults()["conv6"] == (4, 8) and amos.lr_mults()["fc8"] == (3, 6)
    k = build_network("amosnet", num_classes=3, input_size=67, init="kaiming")
    fan_in = 3 * 11 * 11
    assert k.conv1.weight.std().item() == pytest.approx(math.sqrt(2 / fan_in), rel=0.05)
    assert k.fc7.weight.std().item() == pytest.approx(0.005, rel=0.05)
    assert float(k.conv2.bias.detach().abs().max()) == 0.0
    # the input is scaled to unit variance first, so conv maps stay O(1) through the stack
    assert k.conf["input_scale"] == pytest.approx(1 / 60) and list(k.named_children())[0][0] == (
        "scale"
    )
    x = torch.randn(4, 3, 67, 67) * 60
    feats = extract_features(k, x, ["conv1", "conv6"])
    assert 0.3 < feats["conv6"].std().item() < 10
    with pytest.raises(ValueError, match="unknown init 'xavier'"):
        build_network("amosnet", num_classes=3, input_size=67, init="xavier")


# ---- registry -----------------------------------------------------------------------------------
def test_registry():
    assert list(NETWORKS) == ["amosnet", "hybridnet", "caffenet", "placenet"]
    assert {n: s.num_classes for n, s in NETWORKS.items()} == {
        "amosnet": 2543,
        "hybridnet": 2543,
        "caffenet": 1000,
        "placenet": 205,
    }
    assert network_layers("amosnet") == ["conv3", "conv4", "conv5", "conv6", "fc7", "fc8"]
    assert network_layers("hybridnet") == network_layers("amosnet")
    assert network_layers("caffenet") == ["conv3", "conv4", "conv5", "fc6", "fc7", "fc8"]
    assert network_layers("placenet") == network_layers("caffenet")
    assert [PAPER_LAYER_NAME[x] for x in network_layers("caffenet")] == [
        PAPER_LAYER_NAME[x] for x in network_layers("amosnet")
    ]
    assert PAPER_LAYER_NAME["fc6"] == "conv6"
    assert network_mean("caffenet") == CAFFE_MEAN_BGR == (104.00699, 116.66877, 122.67892)
    assert network_mean("placenet") != CAFFE_MEAN_BGR
    assert NETWORKS["amosnet"].family == NETWORKS["hybridnet"].family != NETWORKS["caffenet"].family
    assert NETWORKS["placenet"].default_conf == {
        "name": "placenet",
        "num_classes": 205,
        "input_size": 227,
    }
    for name, spec in NETWORKS.items():  # every feature layer is a layer of the network
        model_layers = [s.name for s in spec.layers]
        assert all(x in model_layers for x in spec.feature_layers), name
    model = build_network("placenet", num_classes=12, input_size=67)
    assert model.conf == {
        "name": "placenet",
        "num_classes": 12,
        "input_size": 67,
        "input_scale": 1.0,
    }
    assert build_network(**model.conf).conf == model.conf
    msg = "unknown network 'x'; expected one of amosnet, hybridnet, caffenet, placenet"
    with pytest.raises(ValueError, match=msg):
        build_network("x")
    with pytest.raises(ValueError, match="unknown network 'alexnet'"):
        network_layers("alexnet")


# ---- features -----------------------------------------------------------------------------------
def _manual(model, x, relus):
    """Activations after the named modules, by forward hooks on a plain forward."""
    seen = {}
    handles = [
        getattr(model, name).register_forward_hook(
            lambda m, i, o, name=name: seen.__setitem__(name, o.detach().clone())
        )
        for name in relus
    ]
    try:
        with torch.no_grad():
            logits = model(x)
    finally:
        for h in handles:
            h.remove()
    return seen, logits


@pytest.mark.parametrize("name", ["amosnet", "caffenet"])
def test_extract_features_post_relu_one_pass(name):
    model = net(name)
    layers = network_layers(name)
    x = torch.randn(2, 3, 227, 227) * 50
    taps = {layer: model.taps[layer] for layer in layers}
    assert taps["conv3"] == "relu3" and taps["fc7"] == "relu7" and taps["fc8"] == "fc8"
    seen, logits = _manual(model, x, [t for t in taps.values()])
    calls = []
    hook = model.conv1.register_forward_hook(lambda *a: calls.append(1))
    try:
        feats = extract_features(model, x, layers)
    finally:
        hook.remove()
    assert len(calls) == 1  # one forward pass for all six layers
    assert list(feats) == layers
    for layer in layers:
        torch.testing.assert_close(feats[layer], seen[taps[layer]], rtol=0, atol=0)
        if layer != "fc8":
            assert float(feats[layer].min()) >= 0.0  # post-ReLU
    assert float(feats["fc8"].min()) < 0.0  # logits, no ReLU, no softmax
    torch.testing.assert_close(feats["fc8"], logits, rtol=0, atol=0)
    expected = {
        "conv3": (2, 384, 13, 13),
        "conv4": (2, 384, 13, 13),
        "conv5": (2, 256, 13, 13),
        "conv6": (2, 256, 13, 13),
        "fc6": (2, 4096),
        "fc7": (2, 4096),
        "fc8": (2, NETWORKS[name].num_classes),
    }
    assert {k: tuple(v.shape) for k, v in feats.items()} == {k: expected[k] for k in layers}
    assert feats["conv3"].is_inference()


def test_extract_features_stops_after_the_last_layer_and_restores_mode():
    model = build_network("amosnet", num_classes=3, input_size=119)
    model.train()
    calls = []
    hooks = [
        getattr(model, n).register_forward_hook(lambda *a, n=n: calls.append(n))
        for n in ("conv3", "conv4", "fc7")
    ]
    try:
        feats = extract_features(model, torch.randn(1, 3, 119, 119), ["conv3"])
    finally:
        for h in hooks:
            h.remove()
    assert calls == ["conv3"]
    assert list(feats) == ["conv3"] and feats["conv3"].shape == (1, 384, 7, 7)
    assert model.training  # eval for the pass only
    # conv layers only: any input size; fc layers: the built size
    assert extract_features(model, torch.randn(1, 3, 99, 99), ["conv5"])["conv5"].shape[1] == 256
    with pytest.raises(ValueError, match="built for 119x119 inputs, got 99x99"):
        extract_features(model, torch.randn(1, 3, 99, 99), ["fc7"])
    with pytest.raises(ValueError, match="amosnet has no layer 'fc6'"):
        extract_features(model, torch.randn(1, 3, 119, 119), ["conv3", "fc6"])
    with pytest.raises(ValueError, match=r"expected a batch \(N, 3, H, W\)"):
        extract_features(model, torch.randn(3, 119, 119), ["conv3"])


# ---- checkpoints --------------------------------------------------------------------------------
def test_check_checkpoint_fits():
    model = build_network("amosnet", num_classes=10, input_size=67)
    check_checkpoint_fits(model, model.state_dict(), "ok.pt")
    other_classes = build_network("amosnet", num_classes=12, input_size=67).state_dict()
    with pytest.raises(ValueError) as err:
        check_checkpoint_fits(model, other_classes, "runs/model.pt")
    assert str(err.value) == (
        "runs/model.pt does not fit amosnet (10 classes, input 67): fc8.weight has shape "
        "(12, 4096) in the checkpoint but (10, 4096) in the network"
    )
    other_size = build_network("amosnet", num_classes=10, input_size=119).state_dict()
    with pytest.raises(ValueError, match=r"fc7.weight has shape \(4096, 2304\) in the checkpoint"):
        check_checkpoint_fits(model, other_size, "x.pt")
    caffenet = build_network("caffenet", num_classes=10, input_size=67).state_dict()
    with pytest.raises(ValueError, match=r"c.pt does not fit amosnet .*: conv6.weight \(shape"):
        check_checkpoint_fits(model, caffenet, "c.pt")
    extra = {**model.state_dict(), "fc9.weight": torch.zeros(2, 2)}
    with pytest.raises(ValueError, match=r"the checkpoint has fc9.weight \(shape \(2, 2\)\)"):
        check_checkpoint_fits(model, extra, "e.pt")


def test_custom_layer_list():
    layers = (Conv("conv1", 4, 3), ReLU("relu1"), Pool("pool1"), FC("fc8", None))
    model = AlexNetStyle(layers, num_classes=3, input_size=9, name="tiny")
    assert [n for n, _ in model.named_children()] == ["conv1", "relu1", "pool1", "flatten", "fc8"]
    assert model.fc8.in_features == 4 * 3 * 3 and model(torch.zeros(2, 3, 9, 9)).shape == (2, 3)
    with pytest.raises(ValueError, match="used twice"):
        AlexNetStyle(layers + (ReLU("relu1"),), num_classes=3, input_size=9)


# ---- preprocessing ------------------------------------------------------------------------------
def _hand(image, y, x, s, mean_bgr, mirror=False):
    """Caffe's transform by hand: crop at (y, x), BGR, float, minus mean, optional mirror."""
    out = np.zeros((3, s, s), np.float32)
    for c_out, c_in in enumerate((2, 1, 0)):
        for i in range(s):
            for j in range(s):
                jj = s - 1 - j if mirror else j
                out[c_out, i, jj] = float(image[y + i, x + j, c_in]) - mean_bgr[c_out]
    return out


def test_preprocess_centre_crop_by_hand():
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (4, 4, 3), dtype=np.uint8)
    mean = (10.0, 20.0, 30.0)
    got = preprocess(image, input_size=2, mean=mean, resize=4)
    assert got.dtype == torch.float32 and got.shape == (3, 2, 2)
    np.testing.assert_array_equal(got.numpy(), _hand(image, 1, 1, 2, mean))
    # element by element: B channel, top-left of the crop = image[1, 1, 2] - 10
    assert got[0, 0, 0].item() == float(image[1, 1, 2]) - 10.0
    assert got[2, 1, 0].item() == float(image[2, 1, 0]) - 30.0
    # default 256 -> 227: centre offset (256 - 227) // 2 = 14, the ImageNet mean
    big = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)
    t = preprocess(big)
    assert t.shape == (3, 227, 227)
    assert t[1, 0, 0].item() == pytest.approx(float(big[14, 14, 1]) - 116.66877, abs=1e-4)
    assert t[0, 226, 226].item() == pytest.approx(float(big[240, 240, 2]) - 104.00699, abs=1e-4)


def test_preprocess_resizes_with_cv2_linear_and_skips_256(monkeypatch):
    import cv2

    rng = np.random.default_rng(4)
    image = rng.integers(0, 256, (7, 5, 3), dtype=np.uint8)
    resized = cv2.resize(image, (4, 4), interpolation=cv2.INTER_LINEAR)
    got = preprocess(image, input_size=2, mean=(0, 0, 0), resize=4)
    np.testing.assert_array_equal(got.numpy(), _hand(resized, 1, 1, 2, (0, 0, 0)))

    def no_resize(*a, **k):
        raise AssertionError("an image already 256x256 must not be resized")

    monkeypatch.setattr(cv2, "resize", no_resize)
    stored = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)  # a curated store's image
    t = preprocess_batch([stored, stored], "caffenet")
    assert t.shape == (2, 3, 227, 227)
    with pytest.raises(AssertionError, match="must not be resized"):
        preprocess(image)


def test_preprocess_train_crop_and_mirror_deterministic():
    rng = np.random.default_rng(5)
    image = rng.integers(0, 256, (6, 6, 3), dtype=np.uint8)
    mean = (1.0, 2.0, 3.0)
    for seed in range(6):  # both mirror states occur over these seeds
        draws = np.random.default_rng(seed)
        y, x, m = int(draws.integers(3)), int(draws.integers(3)), bool(draws.integers(2))
        got = preprocess(
            image, 4, mean, train=True, rng=np.random.default_rng(seed), resize=6
        ).numpy()
        np.testing.assert_array_equal(got, _hand(image, y, x, 4, mean, mirror=m))
    a = preprocess(image, 4, mean, train=True, rng=torch.Generator().manual_seed(7), resize=6)
    b = preprocess(image, 4, mean, train=True, rng=torch.Generator().manual_seed(7), resize=6)
    assert torch.equal(a, b)
    seen = {
        preprocess(image, 4, mean, train=True, rng=torch.Generator().manual_seed(s), resize=6)
        .numpy()
        .tobytes()
        for s in range(12)
    }
    assert len(seen) > 3  # crops and mirrors vary with the seed
    with pytest.raises(TypeError, match="rng must be"):
        preprocess(image, 4, mean, train=True, rng=3, resize=6)


def test_preprocess_mean_image_and_transforms():
    rng = np.random.default_rng(6)
    image = rng.integers(0, 256, (4, 4, 3), dtype=np.uint8)
    mean_img = rng.uniform(0, 255, (3, 4, 4)).astype(np.float32)
    got = preprocess(image, 2, mean_img, resize=4).numpy()
    expected = _hand(image, 1, 1, 2, (0, 0, 0)) - mean_img[:, 1:3, 1:3]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-4)
    with pytest.raises(ValueError, match="mean must be 3 values"):
        preprocess(image, 2, np.zeros((3, 5, 5)), resize=4)
    with pytest.raises(ValueError, match="uint8 RGB image"):
        preprocess(image.astype(np.float32), 2, resize=4)
    big = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)
    val = val_transform("placenet", 227)
    assert val.mean == network_mean("placenet") and not val.train
    assert torch.equal(val(big), preprocess(big, 227, network_mean("placenet")))
    train = train_transform("amosnet", 119)
    assert train.train and train(big, rng=np.random.default_rng(0)).shape == (3, 119, 119)
    import pickle

    assert pickle.loads(pickle.dumps(train)) == train  # DataLoader workers
