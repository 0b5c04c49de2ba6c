"""Training state as plain data: what `torch.load(weights_only=True)` reads back without
pickle. numpy arrays and scalars become tagged tensors (bit for bit, dtype kept), deques
lists; dicts, lists, tuples, numbers, strings, bytes, None and tensors stay as they are.
Anything else is refused, so a checkpoint never silently needs pickle to open."""

from __future__ import annotations

import collections
import json

import numpy as np
import torch

_ARRAY, _SCALAR = "__ndarray__", "__npscalar__"


def to_plain(obj):
    if isinstance(obj, torch.Tensor) or obj is None or isinstance(obj, (bool, int, float, str, bytes)):
        return obj
    if isinstance(obj, np.ndarray):
        if obj.dtype == object:
            raise TypeError("object arrays cannot be stored as plain data")
        return {_ARRAY: torch.from_numpy(np.ascontiguousarray(obj).copy())}
    if isinstance(obj, np.generic):
        return {_SCALAR: torch.from_numpy(np.asarray(obj).reshape(1).copy())}
    if isinstance(obj, dict):
        for key in obj:
            if not isinstance(key, (str, int)):
                raise TypeError(f"plain data needs str or int keys, got {key!r}")
        return type(obj)((k, to_plain(v)) for k, v in obj.items()) if isinstance(obj, collections.OrderedDict) \
            else {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return tuple(to_plain(v) for v in obj)
    if isinstance(obj, (list, collections.deque)):
        return [to_plain(v) for v in obj]
    raise TypeError(f"cannot store a {type(obj).__name__} as plain data")


def from_plain(obj):
    if isinstance(obj, dict):
        if set(obj) == {_ARRAY}:
            return obj[_ARRAY].numpy()
        if set(obj) == {_SCALAR}:
            return obj[_SCALAR].numpy()[0]
        return type(obj)((k, from_plain(v)) for k, v in obj.items())
    if isinstance(obj, tuple):
        return tuple(from_plain(v) for v in obj)
    if isinstance(obj, list):
        return [from_plain(v) for v in obj]
    return obj


def json_round_trip(obj):
    """`obj` as config.json stores it (tuples as lists, other values by str)."""
    return json.loads(json.dumps(obj, default=str))
