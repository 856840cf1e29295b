"""The one checkpoint codec of the torch attackers: arrays, tensors, modules, Adam optimisers and
generators as JSON data, exact to the bit.

An array (numpy, or a tensor's values) is ``{"dtype": "<f4", "shape": [...], "data": base64}``: its
bytes, little-endian, in its own dtype (float32 stays float32, float64 float64), so that a resumed
attacker holds the values an uninterrupted one holds. A checkpoint of an older version (tensors as
base64 without a dtype, or as nested lists) is refused with :class:`OlderCheckpointError`.
"""

from __future__ import annotations

import base64
from typing import Any

import numpy as np
import torch
from torch import nn

from ast_toolkit.agents.base import AgentError

#: The dtypes an array of a checkpoint may have.
_DTYPES = ("<f4", "<f8", "<i8", "|u1")


class OlderCheckpointError(AgentError):
    """A checkpoint an older version wrote that this one cannot continue (by default: its torch state in
    the old format)."""

    def __init__(self, message: str | None = None) -> None:
        super().__init__(message or "written by an older version of ast-toolkit (its torch state in the old "
                         "format), which this version cannot resume")


def array_state(arr: np.ndarray) -> dict[str, Any]:
    """An array as JSON data: its dtype, its shape and its bytes in base64 (exact)."""
    arr = np.asarray(arr)
    dtype = arr.dtype.newbyteorder("<") if arr.dtype.byteorder == ">" else arr.dtype
    if dtype.str not in _DTYPES:
        raise TypeError(f"array_state: dtype {arr.dtype} is not one of {', '.join(_DTYPES)}")
    data = np.ascontiguousarray(arr, dtype=dtype).tobytes()
    return {"dtype": dtype.str, "shape": list(arr.shape), "data": base64.b64encode(data).decode("ascii")}


def load_array(state: Any) -> np.ndarray:
    """The array :func:`array_state` wrote (a new, writable copy).

    Raises:
        OlderCheckpointError: ``state`` is not in this format (an older version's checkpoint).
    """
    if not isinstance(state, dict) or state.keys() != {"dtype", "shape", "data"} or state["dtype"] not in _DTYPES:
        raise OlderCheckpointError()
    return np.frombuffer(base64.b64decode(state["data"]), dtype=state["dtype"]).reshape(state["shape"]).copy()


def tensor_state(t: torch.Tensor) -> dict[str, Any]:
    """A tensor's values as JSON data (:func:`array_state`)."""
    return array_state(t.detach().cpu().numpy())


def load_tensor(state: Any) -> torch.Tensor:
    """The tensor :func:`tensor_state` wrote."""
    return torch.from_numpy(load_array(state))


def module_state(module: nn.Module) -> dict[str, dict]:
    """A module's weights and buffers as JSON data (:func:`tensor_state` per entry)."""
    return {k: tensor_state(v) for k, v in module.state_dict().items()}


def load_module_state(module: nn.Module, state: dict[str, dict]) -> None:
    module.load_state_dict({k: load_tensor(v) for k, v in state.items()})


def adam_state(opt: torch.optim.Adam) -> dict[str, Any]:
    """An Adam optimiser's moments and step counts as JSON data."""
    st = opt.state_dict()["state"]
    return {str(i): {"step": float(s["step"]), "exp_avg": tensor_state(s["exp_avg"]),
                     "exp_avg_sq": tensor_state(s["exp_avg_sq"])} for i, s in st.items()}


def load_adam_state(opt: torch.optim.Adam, state: dict[str, Any]) -> None:
    sd = opt.state_dict()
    sd["state"] = {int(i): {"step": torch.tensor(s["step"]), "exp_avg": load_tensor(s["exp_avg"]),
                            "exp_avg_sq": load_tensor(s["exp_avg_sq"])} for i, s in state.items()}
    opt.load_state_dict(sd)


def generator_state(gen: torch.Generator) -> dict[str, Any]:
    """A torch generator's state as JSON data."""
    return tensor_state(gen.get_state())


def load_generator_state(gen: torch.Generator, state: Any) -> None:
    gen.set_state(load_tensor(state))
