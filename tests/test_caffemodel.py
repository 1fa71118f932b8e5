"""Reading .caffemodel files without Caffe (vprscale.deep.nets.caffemodel).

The files are written byte by byte by the minimal protobuf encoder below, one per format Caffe
has used: new-style ``layer`` with ``shape`` and packed floats, the same with unpacked values,
and legacy V1 ``layers`` with num/channels/height/width (as the BVLC CaffeNet file has them).
"""

import struct

import numpy as np
import pytest
import torch

from vprscale.deep.nets import build_network
from vprscale.deep.nets.alexnet import FC, AlexNetStyle, Conv, Pool, ReLU
from vprscale.deep.nets.caffemodel import (
    CaffeModelError,
    load_caffe_weights,
    read_blobproto,
    read_caffemodel,
    read_caffemodel_layers,
)


# ---- a minimal protobuf encoder -----------------------------------------------------------------
def varint(n: int) -> bytes:
    n &= (1 << 64) - 1
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def key(field: int, wire: int) -> bytes:
    return varint(field << 3 | wire)


def int_field(field: int, value: int) -> bytes:
    return key(field, 0) + varint(value)


def len_field(field: int, payload: bytes | str) -> bytes:
    if isinstance(payload, str):
        payload = payload.encode()
    return key(field, 2) + varint(len(payload)) + payload


def fixed32_field(field: int, value: float) -> bytes:
    return key(field, 5) + struct.pack("<f", value)


def fixed64_field(field: int, value: float) -> bytes:
    return key(field, 1) + struct.pack("<d", value)


def blob(array: np.ndarray, style: str = "shape") -> bytes:
    """A BlobProto: ``shape`` packed/``shape_unpacked`` dims, ``legacy`` 4-D, ``double``."""
    array = np.asarray(array)
    flat = array.ravel()
    if style == "legacy":  # num, channels, height, width (padded with leading 1s), packed data
        dims = (1,) * (4 - array.ndim) + array.shape
        head = b"".join(int_field(f, d) for f, d in zip((1, 2, 3, 4), dims, strict=True))
        return head + len_field(5, flat.astype("<f4").tobytes())
    if style == "shape_unpacked":  # dims and data one field per value
        shape = len_field(7, b"".join(int_field(1, d) for d in array.shape))
        return shape + b"".join(fixed32_field(5, float(v)) for v in flat)
    shape = len_field(7, len_field(1, b"".join(varint(d) for d in array.shape)))
    if style == "double":
        return shape + len_field(8, flat.astype("<f8").tobytes())
    if style == "double_unpacked":
        return shape + b"".join(fixed64_field(8, float(v)) for v in flat)
    assert style == "shape"
    return shape + len_field(5, flat.astype("<f4").tobytes())


def layer(name: str, type_: str, blobs=(), style: str = "shape") -> bytes:
    """A new-style LayerParameter (NetParameter.layer = 100), with fields a reader must skip."""
    body = (
        len_field(1, name)
        + len_field(2, type_)
        + len_field(3, "bottom")  # bottom
        + len_field(4, name)  # top
        + len_field(6, fixed32_field(3, 1.0) + fixed32_field(4, 1.0))  # param {lr_mult decay}
        + len_field(106, int_field(1, 7) + len_field(7, len_field(1, "gaussian")))  # conv_param
        + fixed64_field(999, 0.5)  # an unknown 64-bit field
        + int_field(10, 1)  # phase
    )
    body += b"".join(len_field(7, blob(b, style)) for b in blobs)
    return len_field(100, body)


def v1_layer(name: str, type_enum: int, blobs=(), style: str = "legacy") -> bytes:
    """A V1LayerParameter (NetParameter.layers = 2): name 4, type 5 (enum), blobs 6."""
    body = (
        len_field(2, "bottom")
        + len_field(3, name)
        + len_field(4, name)
        + int_field(5, type_enum)
        + fixed32_field(7, 1.0)  # blobs_lr
        + fixed32_field(8, 1.0)  # weight_decay
    )
    body += b"".join(len_field(6, blob(b, style)) for b in blobs)
    return len_field(2, body)


def v0_layer(name: str, type_: str, blobs=()) -> bytes:
    """A V1 wrapper around a V0LayerParameter (name 1, type 2, blobs 50)."""
    v0 = len_field(1, name) + len_field(2, type_) + int_field(3, 4)
    v0 += b"".join(len_field(50, blob(b, "legacy")) for b in blobs)
    return len_field(2, len_field(1, v0))


def net(*layers: bytes, name: str = "TestNet") -> bytes:
    return len_field(1, name) + len_field(3, "data") + int_field(4, 10) + b"".join(layers)


def tiny_model() -> AlexNetStyle:
    layers = (Conv("conv1", 4, 3, group=1), ReLU("relu1"), Pool("pool1"), FC("fc8", None))
    torch.manual_seed(0)
    return AlexNetStyle(layers, num_classes=3, input_size=9, name="tiny")


def tiny_blobs(seed: int = 0) -> dict[str, list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    return {
        "conv1": [rng.standard_normal((4, 3, 3, 3)), rng.standard_normal(4)],
        "fc8": [rng.standard_normal((3, 36)), rng.standard_normal(3)],
    }


def assert_loaded(model, blobs):
    for name, (w, b) in blobs.items():
        module = getattr(model, name)
        np.testing.assert_array_equal(module.weight.detach().numpy(), w.astype(np.float32))
        np.testing.assert_array_equal(module.bias.detach().numpy(), b.astype(np.float32))


# ---- formats ------------------------------------------------------------------------------------
def test_new_style_shape_and_packed_floats(tmp_path):
    blobs = tiny_blobs()
    path = tmp_path / "new.caffemodel"
    path.write_bytes(
        net(
            layer("data", "Input"),
            layer("conv1", "Convolution", blobs["conv1"]),
            layer("relu1", "ReLU"),
            layer("fc8", "InnerProduct", blobs["fc8"]),
        )
    )
    read = read_caffemodel(path)
    assert list(read) == ["conv1", "fc8"]  # layers without blobs are left out
    for name in read:
        for got, want in zip(read[name], blobs[name], strict=True):
            assert got.dtype == np.float32 and got.shape == want.shape
            np.testing.assert_array_equal(got, want.astype(np.float32))
    types = {x.name: x.type for x in read_caffemodel_layers(path)}
    assert types == {
        "data": "Input",
        "conv1": "Convolution",
        "relu1": "ReLU",
        "fc8": "InnerProduct",
    }
    model = tiny_model()
    assert load_caffe_weights(model, path) == ["conv1", "fc8"]
    assert_loaded(model, blobs)


def test_new_style_unpacked_floats_and_dims(tmp_path):
    blobs = tiny_blobs(1)
    path = tmp_path / "unpacked.caffemodel"
    path.write_bytes(
        net(
            layer("conv1", "Convolution", blobs["conv1"], style="shape_unpacked"),
            layer("fc8", "InnerProduct", blobs["fc8"], style="shape_unpacked"),
        )
    )
    model = tiny_model()
    assert load_caffe_weights(model, path) == ["conv1", "fc8"]
    assert_loaded(model, blobs)


def test_double_data(tmp_path):
    blobs = tiny_blobs(2)
    path = tmp_path / "double.caffemodel"
    path.write_bytes(
        net(
            layer("conv1", "Convolution", blobs["conv1"], style="double"),
            layer("fc8", "InnerProduct", blobs["fc8"], style="double_unpacked"),
        )
    )
    read = read_caffemodel(path)
    assert read["conv1"][0].dtype == np.float32
    np.testing.assert_array_equal(read["fc8"][0], blobs["fc8"][0].astype(np.float32))
    np.testing.assert_array_equal(read["conv1"][1], blobs["conv1"][1].astype(np.float32))


def test_legacy_v1_layers_with_num_channels_height_width(tmp_path):
    blobs = tiny_blobs(3)
    path = tmp_path / "v1.caffemodel"
    path.write_bytes(
        net(
            v1_layer("data", 5),
            v1_layer("conv1", 4, blobs["conv1"]),
            v1_layer("relu1", 18),
            v1_layer("fc8", 14, blobs["fc8"]),
        )
    )
    read = read_caffemodel(path)
    assert [b.shape for b in read["conv1"]] == [(4, 3, 3, 3), (1, 1, 1, 4)]
    assert [b.shape for b in read["fc8"]] == [(1, 1, 3, 36), (1, 1, 1, 3)]  # legacy 4-D fc
    types = {x.name: x.type for x in read_caffemodel_layers(path)}
    assert types["conv1"] == "Convolution" and types["fc8"] == "InnerProduct"
    model = tiny_model()
    assert load_caffe_weights(model, path) == ["conv1", "fc8"]
    assert_loaded(model, blobs)  # reshaped to (3, 36) and (3,)


def test_v0_layers_inside_v1(tmp_path):
    blobs = tiny_blobs(4)
    path = tmp_path / "v0.caffemodel"
    path.write_bytes(
        net(
            v0_layer("conv1", "conv", blobs["conv1"]), v0_layer("fc8", "innerproduct", blobs["fc8"])
        )
    )
    model = tiny_model()
    load_caffe_weights(model, path)
    assert_loaded(model, blobs)
    assert read_caffemodel_layers(path)[0].type == "conv"


def test_mean_binaryproto(tmp_path):
    mean = np.random.default_rng(5).uniform(0, 255, (1, 3, 4, 4)).astype(np.float32)
    path = tmp_path / "mean.binaryproto"
    path.write_bytes(blob(mean, "legacy"))
    np.testing.assert_array_equal(read_blobproto(path), mean)


# ---- refusals -----------------------------------------------------------------------------------
def test_wrong_shape_refused_and_nothing_loaded(tmp_path):
    blobs = tiny_blobs(6)
    blobs["fc8"][0] = np.zeros((3, 35))
    path = tmp_path / "wrong.caffemodel"
    path.write_bytes(
        net(
            layer("conv1", "Convolution", blobs["conv1"]),
            layer("fc8", "InnerProduct", blobs["fc8"]),
        )
    )
    model = tiny_model()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    with pytest.raises(CaffeModelError) as err:
        load_caffe_weights(model, path)
    msg = str(err.value)
    assert str(path) in msg and "'fc8'" in msg and "(3, 35)" in msg and "(3, 36)" in msg
    for k, v in model.state_dict().items():  # conv1 (which fits) was not copied either
        assert torch.equal(v, before[k]), k
    # a legacy blob whose leading dims are not 1 does not fit either
    bad = tmp_path / "bad4d.caffemodel"
    w = np.zeros((2, 1, 3, 18))
    bad.write_bytes(
        net(v1_layer("fc8", 14, [w, np.zeros(3)]), v1_layer("conv1", 4, blobs["conv1"]))
    )
    with pytest.raises(CaffeModelError, match=r"shape \(2, 1, 3, 18\) in the file"):
        load_caffe_weights(model, bad)


def test_truncated_and_garbage_files_refused(tmp_path):
    data = net(
        layer("conv1", "Convolution", tiny_blobs()["conv1"]),
        layer("fc8", "InnerProduct", tiny_blobs()["fc8"]),
    )
    path = tmp_path / "trunc.caffemodel"
    path.write_bytes(data[: len(data) - 7])
    with pytest.raises(CaffeModelError) as err:
        read_caffemodel(path)
    msg = str(err.value)
    assert str(path) in msg and "at byte" in msg and "truncated or corrupt" in msg
    offset = int(msg.split("at byte ")[1].split()[0])
    assert 0 <= offset < len(data)
    text = tmp_path / "deploy.prototxt"
    text.write_text('name: "CaffeNet"\nlayer {\n  name: "conv1"\n}\n')
    with pytest.raises(CaffeModelError, match=r"deploy.prototxt: not a readable caffemodel"):
        read_caffemodel(text)
    garbage = tmp_path / "garbage.caffemodel"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(CaffeModelError, match=r"garbage.caffemodel: .* at byte \d+"):
        read_caffemodel(garbage)
    empty = tmp_path / "empty.caffemodel"
    empty.write_bytes(b"")
    with pytest.raises(CaffeModelError, match="no layer with weights"):
        read_caffemodel(empty)
    with pytest.raises(FileNotFoundError, match="caffemodel not found"):
        read_caffemodel(tmp_path / "missing.caffemodel")
    # a blob whose shape and data disagree
    w = np.zeros((2, 3))
    lying = len_field(7, len_field(1, varint(2) + varint(4))) + len_field(
        5, w.astype("<f4").tobytes()
    )
    odd = tmp_path / "odd.caffemodel"
    odd.write_bytes(net(len_field(100, len_field(1, "fc8") + len_field(7, lying))))
    with pytest.raises(CaffeModelError, match=r"shape \(2, 4\) with 6 values"):
        read_caffemodel(odd)


def test_partial_loading_and_missing_layers(tmp_path):
    blobs = tiny_blobs(7)
    path = tmp_path / "convonly.caffemodel"
    path.write_bytes(net(layer("conv1", "Convolution", blobs["conv1"])))
    model = tiny_model()
    fc8 = model.fc8.weight.detach().clone()
    assert load_caffe_weights(model, path, layers=["conv1"]) == ["conv1"]
    np.testing.assert_array_equal(
        model.conv1.weight.detach().numpy(), blobs["conv1"][0].astype(np.float32)
    )
    assert torch.equal(model.fc8.weight, fc8)
    with pytest.raises(CaffeModelError, match=r"has no layer 'fc8' \(needed for fc8\)"):
        load_caffe_weights(model, path)
    with pytest.raises(CaffeModelError, match=r"the network has no such conv/fc layer"):
        load_caffe_weights(model, path, layers=["conv6"])


def test_hybridnet_init_from_caffenet_layers_and_amosnet_aliases(tmp_path):
    """conv1-conv5 of a CaffeNet-shaped file into HybridNet; fc7_new/fc8_new into AMOSNet."""
    source = build_network("caffenet", num_classes=3, input_size=67)
    sd = {k: v.numpy() for k, v in source.state_dict().items()}
    convs = [f"conv{i}" for i in range(1, 6)]
    path = tmp_path / "caffenet_small.caffemodel"
    path.write_bytes(
        net(*[layer(n, "Convolution", [sd[f"{n}.weight"], sd[f"{n}.bias"]]) for n in convs])
        + layer("fc6", "InnerProduct", [sd["fc6.weight"], sd["fc6.bias"]])
    )
    hybrid = build_network("hybridnet", num_classes=3, input_size=67)
    conv6 = hybrid.conv6.weight.detach().clone()
    assert load_caffe_weights(hybrid, path, layers=convs) == convs
    for n in convs:
        assert torch.equal(getattr(hybrid, n).weight, getattr(source, n).weight)
    assert torch.equal(hybrid.conv6.weight, conv6)

    amos_src = build_network("amosnet", num_classes=3, input_size=67)
    asd = {k: v.numpy() for k, v in amos_src.state_dict().items()}
    names = {"fc7": "fc7_new", "fc8": "fc8_new"}
    authors = tmp_path / "AmosNet.caffemodel"
    authors.write_bytes(
        net(
            *[
                layer(names.get(n, n), "X", [asd[f"{n}.weight"], asd[f"{n}.bias"]])
                for n in amos_src.param_layers()
            ]
        )
    )
    amos = build_network("amosnet", num_classes=3, input_size=67)
    assert load_caffe_weights(amos, authors) == amos_src.param_layers()
    for k, v in amos.state_dict().items():
        assert torch.equal(v, amos_src.state_dict()[k]), k


def test_real_caffenet_reproduces_weights_exactly(tmp_path):
    """A full 227 CaffeNet (61M parameters) from a legacy V1 file like BVLC's."""
    model = build_network("caffenet")
    rng = np.random.default_rng(8)
    path = tmp_path / "bvlc_reference_caffenet.caffemodel"
    written = {}
    with open(path, "wb") as fh:
        fh.write(net(v1_layer("data", 5)))
        for name in model.param_layers():
            m = getattr(model, name)
            w = rng.random(tuple(m.weight.shape), dtype=np.float32) - 0.5
            b = rng.random(tuple(m.bias.shape), dtype=np.float32) - 0.5
            written[name] = (w, b)
            v1_type = 4 if name.startswith("conv") else 14  # CONVOLUTION / INNER_PRODUCT
            fh.write(v1_layer(name, v1_type, [w, b]))
            fh.write(v1_layer("relu" + name[-1], 18))
    assert load_caffe_weights(model, path) == [
        "conv1",
        "conv2",
        "conv3",
        "conv4",
        "conv5",
        "fc6",
        "fc7",
        "fc8",
    ]
    for name, (w, b) in written.items():
        assert np.array_equal(getattr(model, name).weight.detach().numpy(), w), name
        assert np.array_equal(getattr(model, name).bias.detach().numpy(), b), name
