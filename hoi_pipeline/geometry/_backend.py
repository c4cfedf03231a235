"""Pick numpy or torch for array algebra written once for both.

Functions written against this module use only operations whose names and positional
arguments agree between numpy and torch (``stack``, ``concatenate``, ``sqrt``, ``where``,
``arctan2``, ``amin``, ``clip``, ``@``, ``.swapaxes``, ``.sum(axis)``), so one body serves numpy
callers (data generation, evaluation) and torch callers (training losses, with autograd).

torch is never imported here: a tensor can only exist if its caller already imported torch, so
numpy-only callers do not pay torch's import time.
"""

import sys
from types import ModuleType

import numpy as np


def _torch_tensor_type():
    torch = sys.modules.get("torch")
    return None if torch is None else torch.Tensor


def array_module(*arrays) -> ModuleType:
    """The module (``numpy`` or ``torch``) to compute with for these arrays.

    Returns ``torch`` if any argument is a ``torch.Tensor``, else ``numpy``. Lists, tuples and
    scalars count as numpy.
    """
    tensor_type = _torch_tensor_type()
    if tensor_type is not None and any(isinstance(a, tensor_type) for a in arrays):
        return sys.modules["torch"]
    return np


def as_array(value, like):
    """``value`` as an array of the same kind, float dtype and device as ``like``.

    Args:
        value: array-like (numpy array, tensor, list, scalar).
        like: numpy array or torch tensor; its dtype is kept when it is floating point, else
            float64 (numpy) / torch's default float dtype (torch).
    """
    tensor_type = _torch_tensor_type()
    if tensor_type is not None and isinstance(like, tensor_type):
        torch = sys.modules["torch"]
        dtype = like.dtype if like.is_floating_point() else torch.get_default_dtype()
        return torch.as_tensor(value, dtype=dtype, device=like.device)
    like = np.asarray(like)
    dtype = like.dtype if np.issubdtype(like.dtype, np.floating) else np.float64
    return np.asarray(value, dtype=dtype)


def as_float_array(x):
    """``x`` itself if it is a floating-point tensor/array, else a float numpy array of it."""
    return as_array(x, x)


def as_float_arrays(*values):
    """All values as float arrays of one kind, so that mixed arguments compute together.

    If any value is a torch tensor, every value becomes a tensor with the dtype and device of
    the first tensor (a numpy K with torch points, say); otherwise each becomes a float numpy
    array (float dtypes kept, others float64).
    """
    tensor_type = _torch_tensor_type()
    tensors = [] if tensor_type is None else [v for v in values if isinstance(v, tensor_type)]
    if tensors:
        reference = as_float_array(tensors[0])
        return tuple(as_array(v, reference) for v in values)
    return tuple(as_float_array(v) for v in values)
