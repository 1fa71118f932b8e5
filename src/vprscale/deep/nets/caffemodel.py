"""Caffe weights without Caffe: a reader of the protobuf wire format of ``.caffemodel`` files.

A ``.caffemodel`` is a serialised ``caffe.NetParameter`` (``src/caffe/proto/caffe.proto``). We
read only what weights need, straight from the wire format (no protobuf package, no Caffe):

- ``NetParameter``: ``name`` = 1, ``layer`` = 100 (LayerParameter), legacy ``layers`` = 2
  (V1LayerParameter);
- ``LayerParameter``: ``name`` = 1, ``type`` = 2 (string), ``blobs`` = 7;
- ``V1LayerParameter``: ``name`` = 4, ``type`` = 5 (enum), ``blobs`` = 6, and the still older
  ``layer`` = 1 (V0LayerParameter: ``name`` = 1, ``type`` = 2 string, ``blobs`` = 50; the
  original Places205 prototxt is in this format, its ``_upgraded`` files and BVLC's CaffeNet
  in V1);
- ``BlobProto``: ``shape`` = 7 (BlobShape: ``dim`` = 1, int64, packed or not), legacy 4-D
  ``num``, ``channels``, ``height``, ``width`` = 1, 2, 3, 4; ``data`` = 5 (float, packed as
  written by Caffe, or one fixed32 per value, which is read value by value and so is slow for
  large blobs), ``double_data`` = 8 (double, packed or not).

Every other field is skipped by its wire type. A blob's shape is ``shape.dim`` when present, else
the legacy (num, channels, height, width) (absent ones are 0, as in Caffe, so a count mismatch
is reported), else (count,). A malformed file raises :class:`CaffeModelError` naming the file and
the byte offset.

Weights map to modules by layer name (:func:`load_caffe_weights`): blob 0 is the weight, blob 1
the bias. Caffe's conv weights are (out, in/group, kh, kw) like PyTorch's and fc weights
(out, in); legacy files store fc weights as (1, 1, out, in) and biases as (1, 1, 1, out), which
are reshaped after checking that only leading 1s differ.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "CaffeLayer",
    "CaffeModelError",
    "load_caffe_weights",
    "read_blobproto",
    "read_caffemodel",
    "read_caffemodel_layers",
]


class CaffeModelError(ValueError):
    """A file that is not a readable caffemodel (truncated, corrupt, or something else)."""


# V1LayerParameter.LayerType values of layers that can carry blobs (and a few common others).
V1_LAYER_TYPES = {
    0: "None",
    1: "Accuracy",
    4: "Convolution",
    5: "Data",
    6: "Dropout",
    14: "InnerProduct",
    15: "LRN",
    17: "Pooling",
    18: "ReLU",
    20: "Softmax",
    21: "SoftmaxWithLoss",
    39: "Deconvolution",
}

_VARINT, _I64, _LEN, _I32 = 0, 1, 2, 5


@dataclass
class CaffeLayer:
    """One layer of a caffemodel with its parameter blobs (float32, shaped)."""

    name: str
    type: str
    blobs: list[np.ndarray] = field(default_factory=list)


class _Reader:
    """Protobuf wire-format fields of a byte buffer, with absolute offsets for error messages."""

    def __init__(self, data: bytes, path: str) -> None:
        self.data = data
        self.path = path

    def fail(self, offset: int, what: str) -> CaffeModelError:
        return CaffeModelError(
            f"{self.path}: not a readable caffemodel (truncated or corrupt?): at byte {offset} "
            f"of {len(self.data)}, {what}"
        )

    def varint(self, pos: int, end: int) -> tuple[int, int]:
        result, shift, start = 0, 0, pos
        data = self.data
        while True:
            if pos >= end:
                raise self.fail(start, "varint runs past the end of its message")
            byte = data[pos]
            pos += 1
            result |= (byte & 0x7F) << shift
            if not byte & 0x80:
                return result, pos
            shift += 7
            if shift >= 70:
                raise self.fail(start, "varint longer than 10 bytes")

    def fields(self, start: int, end: int):
        """Yield ``(field, wire_type, value, offset)``; LEN values are ``(start, end)`` spans."""
        pos = start
        while pos < end:
            offset = pos
            key, pos = self.varint(pos, end)
            number, wire = key >> 3, key & 7
            if number == 0:
                raise self.fail(offset, "field number 0")
            if wire == _VARINT:
                value, pos = self.varint(pos, end)
            elif wire == _I64:
                if pos + 8 > end:
                    raise self.fail(offset, f"8-byte field {number} runs past the end")
                value, pos = (pos, pos + 8), pos + 8
            elif wire == _LEN:
                length, pos = self.varint(pos, end)
                if pos + length > end:
                    where = "the file" if end == len(self.data) else f"its message (at {end})"
                    raise self.fail(
                        offset, f"field {number} of {length} bytes runs past the end of {where}"
                    )
                value, pos = (pos, pos + length), pos + length
            elif wire == _I32:
                if pos + 4 > end:
                    raise self.fail(offset, f"4-byte field {number} runs past the end")
                value, pos = (pos, pos + 4), pos + 4
            else:
                raise self.fail(offset, f"unsupported wire type {wire} (field {number})")
            yield number, wire, value, offset

    def string(self, span: tuple[int, int], offset: int) -> str:
        try:
            return self.data[span[0] : span[1]].decode("utf-8")
        except UnicodeDecodeError:
            raise self.fail(offset, "a layer name that is not UTF-8") from None

    def packed_varints(self, span: tuple[int, int]) -> list[int]:
        values, pos = [], span[0]
        while pos < span[1]:
            value, pos = self.varint(pos, span[1])
            values.append(value)
        return values

    def floats(self, span: tuple[int, int], dtype: str, offset: int) -> np.ndarray:
        size = np.dtype(dtype).itemsize
        n_bytes = span[1] - span[0]
        if n_bytes % size:
            raise self.fail(offset, f"packed data of {n_bytes} bytes is not a multiple of {size}")
        return np.frombuffer(self.data, dtype=dtype, count=n_bytes // size, offset=span[0])


def _int64(value: int) -> int:
    return value - (1 << 64) if value >= 1 << 63 else value


def _blob(reader: _Reader, start: int, end: int, offset: int) -> np.ndarray:
    dims: list[int] | None = None
    legacy: dict[int, int] = {}
    chunks: list[np.ndarray] = []
    doubles: list[np.ndarray] = []
    singles: list[int] = []  # offsets of unpacked float values
    single_doubles: list[int] = []
    for number, wire, value, at in reader.fields(start, end):
        if number == 7 and wire == _LEN:  # shape: BlobShape
            dims = [] if dims is None else dims
            for n2, w2, v2, at2 in reader.fields(*value):
                if n2 != 1:
                    continue
                if w2 == _LEN:
                    dims.extend(_int64(v) for v in reader.packed_varints(v2))
                elif w2 == _VARINT:
                    dims.append(_int64(v2))
                else:
                    raise reader.fail(at2, f"shape.dim with wire type {w2}")
        elif number in (1, 2, 3, 4) and wire == _VARINT:
            legacy[number] = _int64(value)
        elif number == 5:
            if wire == _LEN:
                chunks.append(reader.floats(value, "<f4", at))
            elif wire == _I32:
                singles.append(value[0])
            else:
                raise reader.fail(at, f"blob data with wire type {wire}")
        elif number == 8:
            if wire == _LEN:
                doubles.append(reader.floats(value, "<f8", at))
            elif wire == _I64:
                single_doubles.append(value[0])
            else:
                raise reader.fail(at, f"blob double_data with wire type {wire}")
    if singles:
        chunks.append(_gather(reader.data, singles, "<f4"))
    if single_doubles:
        doubles.append(_gather(reader.data, single_doubles, "<f8"))
    if chunks and doubles:
        raise reader.fail(offset, "a blob with both float and double data")
    parts = chunks or doubles
    if not parts:
        data = np.zeros(0, np.float32)
    elif len(parts) == 1:
        data = parts[0].astype(np.float32)  # a copy: never a view of the file's bytes
    else:
        data = np.concatenate(parts).astype(np.float32, copy=False)
    if dims is not None:
        shape = tuple(dims)
    elif legacy:
        shape = tuple(legacy.get(i, 0) for i in (1, 2, 3, 4))
    else:
        shape = (data.size,)
    if any(d < 0 for d in shape) or int(np.prod(shape, dtype=np.int64)) != data.size:
        raise reader.fail(
            offset, f"a blob of shape {shape} with {data.size} values (shape and data disagree)"
        )
    return data.reshape(shape)


def _gather(data: bytes, offsets: list[int], dtype: str) -> np.ndarray:
    """Values of one-per-field (unpacked) floats or doubles at the given byte offsets."""
    size = np.dtype(dtype).itemsize
    raw = np.frombuffer(data, dtype=np.uint8)
    idx = np.asarray(offsets, dtype=np.int64)[:, None] + np.arange(size)
    return raw[idx].copy().view(dtype).reshape(-1)


def _layer(reader: _Reader, span: tuple[int, int], offset: int, version: int) -> CaffeLayer:
    # version 2: LayerParameter, 1: V1LayerParameter, 0: V0LayerParameter
    name_field, type_field, blobs_field = {2: (1, 2, 7), 1: (4, 5, 6), 0: (1, 2, 50)}[version]
    name, type_, blobs = "", "", []
    nested: CaffeLayer | None = None
    for number, wire, value, at in reader.fields(*span):
        if number == name_field and wire == _LEN:
            name = reader.string(value, at)
        elif number == type_field:
            if wire == _LEN:
                type_ = reader.string(value, at)
            elif wire == _VARINT:
                type_ = V1_LAYER_TYPES.get(value, f"V1 type {value}")
        elif number == blobs_field and wire == _LEN:
            blobs.append(_blob(reader, *value, at))
        elif version == 1 and number == 1 and wire == _LEN:
            nested = _layer(reader, value, at, 0)
    if nested is not None:  # a V1 wrapper of a V0 layer
        name = name or nested.name
        type_ = type_ or nested.type
        blobs = blobs or nested.blobs
    return CaffeLayer(name, type_, blobs)


def _read_bytes(path: str | os.PathLike) -> tuple[bytes, str]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"caffemodel not found: {path}")
    return path.read_bytes(), str(path)


def read_caffemodel_layers(path: str | os.PathLike) -> list[CaffeLayer]:
    """Every layer of a caffemodel (new-style ``layer`` and legacy ``layers``) in file order."""
    data, name = _read_bytes(path)
    reader = _Reader(data, name)
    layers = []
    for number, wire, value, at in reader.fields(0, len(data)):
        if wire != _LEN:
            continue
        if number == 100:
            layers.append(_layer(reader, value, at, 2))
        elif number == 2:
            layers.append(_layer(reader, value, at, 1))
    return layers


def read_caffemodel(path: str | os.PathLike) -> dict[str, list[np.ndarray]]:
    """Layer name -> its blobs (float32, shaped), for the layers that have blobs, in file order.

    Raises :class:`CaffeModelError` for a truncated or corrupt file (naming the byte offset), a
    file with no weights, or two weighted layers of the same name.
    """
    layers = read_caffemodel_layers(path)
    out: dict[str, list[np.ndarray]] = {}
    for layer in layers:
        if not layer.blobs:
            continue
        if layer.name in out:
            raise CaffeModelError(f"{path}: two layers named {layer.name!r} have weights")
        out[layer.name] = layer.blobs
    if not out:
        raise CaffeModelError(
            f"{path}: no layer with weights found ({len(layers)} layers read); "
            "not a caffemodel (a prototxt or a mean file?)"
        )
    return out


def read_blobproto(path: str | os.PathLike) -> np.ndarray:
    """A single serialised ``BlobProto``, e.g. a mean file (``imagenet_mean.binaryproto``).

    Mean files are (1, 3, 256, 256) B, G, R; ``read_blobproto(p)[0]`` is a mean image for
    :mod:`vprscale.deep.nets.preprocess` and ``.mean(axis=(1, 2))`` its per-channel mean.
    """
    data, name = _read_bytes(path)
    reader = _Reader(data, name)
    return _blob(reader, 0, len(data), 0)


def _fit(blob: np.ndarray, shape: tuple[int, ...]) -> np.ndarray | None:
    """``blob`` reshaped to ``shape`` if they differ only by leading 1s (legacy 4-D blobs)."""
    if blob.shape == shape:
        return blob
    a = list(blob.shape)
    while a and a[0] == 1 and len(a) > len(shape):
        a.pop(0)
    return blob.reshape(shape) if tuple(a) == shape else None


def blob_name(model, layer: str, blobs: dict) -> str | None:
    """The name under which ``blobs`` (a :func:`read_caffemodel` result) holds module
    ``layer`` of ``model``: the layer's own name or its Caffe alias (``model.caffe_names``, e.g.
    ``fc7`` -> ``fc7_new``); None when the file has neither."""
    alias = (getattr(model, "caffe_names", {}) or {}).get(layer)
    return next((n for n in (layer, alias) if n is not None and n in blobs), None)


def load_caffe_weights(model, path: str | os.PathLike, layers=None, blobs=None) -> list[str]:
    """Copy a caffemodel's weights into ``model`` by layer name; return the layers loaded.

    ``layers``: module names to load (default: every conv and fc layer of the model), e.g.
    ``["conv1", …, "conv5"]`` to initialise HybridNet from CaffeNet; ``blobs``: the file as
    :func:`read_caffemodel` read it, if the caller has it already. A module is matched to the
    file's layer of the same name or of its Caffe alias (``model.caffe_names``, e.g. ``fc7`` ->
    ``fc7_new`` for the authors' AMOSNet/HybridNet files). Every shape is checked before anything
    is copied; a layer missing from the file or a blob of another shape raises
    :class:`CaffeModelError` naming the file, the layer and both shapes.
    """
    import torch

    blobs = read_caffemodel(path) if blobs is None else blobs
    children = dict(model.named_children())
    params = getattr(model, "param_layers", None)
    default = (
        params()
        if callable(params)
        else [n for n, m in children.items() if isinstance(m, torch.nn.Conv2d | torch.nn.Linear)]
    )
    wanted = list(default if layers is None else dict.fromkeys(layers))
    aliases = dict(getattr(model, "caffe_names", {}) or {})
    plan = []
    for layer in wanted:
        module = children.get(layer)
        if module is None or not hasattr(module, "weight"):
            raise CaffeModelError(
                f"{path}: cannot load layer {layer!r}: the network has no such conv/fc layer "
                f"(its layers: {', '.join(default)})"
            )
        found = blob_name(model, layer, blobs)
        if found is None:
            names = [layer] + ([aliases[layer]] if layer in aliases else [])
            raise CaffeModelError(
                f"{path} has no layer {' or '.join(map(repr, names))} (needed for {layer}); "
                f"layers with weights in the file: {', '.join(blobs)}"
            )
        targets = [module.weight] + ([module.bias] if module.bias is not None else [])
        if len(blobs[found]) != len(targets):
            raise CaffeModelError(
                f"{path}: layer {found!r} has {len(blobs[found])} blobs, {layer} needs "
                f"{len(targets)} (weight{', bias' if len(targets) == 2 else ''})"
            )
        arrays = []
        for kind, blob, param in zip(("weight", "bias"), blobs[found], targets, strict=False):
            shape = tuple(param.shape)
            fitted = _fit(blob, shape)
            if fitted is None:
                raise CaffeModelError(
                    f"{path}: layer {found!r} {kind} has shape {blob.shape} in the file but "
                    f"{layer}.{kind} has {shape} in the network "
                    f"({getattr(model, 'conf', {}).get('name', type(model).__name__)})"
                )
            arrays.append((param, fitted))
        plan.append((layer, arrays))
    with torch.no_grad():
        for _, arrays in plan:
            for param, array in arrays:
                param.copy_(torch.from_numpy(np.ascontiguousarray(array)))
    return [layer for layer, _ in plan]
