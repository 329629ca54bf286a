"""Every place where the package relies on a library's internals, in one module.

Each entry names the library version it was written against; ``tests/test_compat.py`` fails when the
library stops behaving as assumed here, so an upgrade breaks one test with a clear name instead of a
figure downstream. Everything else in the package uses public APIs only.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any, get_type_hints

import torch

__all__ = [
    "DataBatch",
    "set_num_graphs",
    "cpu_has_native_bf16",
    "cpu_has_avx512",
    "cpu_gemm",
    "callable_builds",
    "checkpoint_callback_state",
    "is_user_config_error",
    "LIGHTNING_CLI_CKPT_HOOK",
]


# --- torch_geometric (written against 2.8.1) ---------------------------------------------------------------

def _data_batch_class() -> type:
    from torch_geometric.data import Batch

    # ``Batch``'s metaclass builds one class per data class (``DataBatch`` for ``Data``) on every call;
    # constructing that class directly skips the per-call class lookup and ``inspect.signature``
    # (about 0.15 ms, a third of a fast batch).
    return type(Batch())


#: The class PyG's ``Batch`` metaclass builds for batches of ``Data`` (``DataBatch``).
DataBatch: type = _data_batch_class()


def set_num_graphs(batch: Any, size: int) -> None:
    """Tell a ``Batch`` built without ``Batch.from_data_list`` how many graphs it holds.

    ``Batch.num_graphs`` reads the private ``_num_graphs`` first (then falls back to ``ptr`` / ``batch``,
    which costs a reduction over the batch vector on every call).
    """
    batch._num_graphs = size


# --- torch (written against 2.13.0) -------------------------------------------------------------------------

def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bfloat16 products natively: AVX-512 BF16 or AMX tiles.

    torch exposes its cpuinfo probes only as private functions of ``torch.cpu``; elsewhere bfloat16 is
    emulated, so ``message_precision="auto"`` uses bfloat16 only where this is true. Both imply AVX-512: where ATen
    is capped below it (``ATEN_CPU_CAPABILITY=avx2``, :func:`cpu_has_avx512`) this answers ``False`` too, so that
    capping the ISA emulates an AVX2-only CPU's choices.
    """
    return bool(torch.backends.mkldnn.is_available() and cpu_has_avx512()
                and (torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()))


def cpu_has_avx512() -> bool:
    """Whether ATen runs its AVX-512 kernels on this CPU: ``torch.backends.cpu.get_cpu_capability()`` (public; the
    CPU's flags as cpuinfo reads them, capped by the ``ATEN_CPU_CAPABILITY`` environment variable) is ``AVX512``.
    An AVX2-only CPU (or one capped to AVX2) answers ``False``."""
    return torch.backends.cpu.get_cpu_capability().upper().startswith("AVX512")


def cpu_gemm() -> str:
    """What ``model.gemm="auto"`` computes the fast path's float32 products with on this CPU: ``"onednn"`` where
    AVX-512 runs (:func:`cpu_has_avx512`) and oneDNN is built in, ``"aten"`` (``F.linear``: MKL) elsewhere.

    The rule is what was measured (``docs/performance.md``, "Which products"): on an AVX-512 AMD EPYC oneDNN's
    narrow products (150,000 x 35 x 35) run at 1.7x MKL's and the training step gains 1.35x from them; on an
    AVX2-only AMD EPYC the oneDNN path moved 2.7x the bytes and lost to eager (0.92x and 0.83x).
    """
    return "onednn" if torch.backends.mkldnn.is_available() and cpu_has_avx512() else "aten"


# --- jsonargparse (written against 4.54.0) -------------------------------------------------------------------

def callable_builds(factory: Callable | None, kind: type) -> bool:
    """Whether ``factory`` builds a ``kind``: a subclass of it, a function annotated to return one, or a
    ``functools.partial`` of either.

    jsonargparse (4.54) makes of a ``class_path`` with ``init_args`` given for a callable type a
    ``partial(<caller>, <instantiator>, <class>, **init_args)``: the first class among the partial's function and
    arguments is what it builds (``tests/models/test_module.py`` checks it on a parsed config).
    """
    while isinstance(factory, functools.partial):
        classes = [a for a in (factory.func, *factory.args) if inspect.isclass(a)]
        if classes:
            return issubclass(classes[0], kind)
        factory = factory.func
    if inspect.isfunction(factory):
        try:
            factory = get_type_hints(factory).get("return")
        except (NameError, TypeError):  # an annotation that does not resolve: not known to build anything
            return False
    return inspect.isclass(factory) and issubclass(factory, kind)


# --- lightning (written against 2.6.6) ----------------------------------------------------------------------

def checkpoint_callback_state(checkpoint: dict, kind: str = "ModelCheckpoint",
                              monitored: bool | None = True) -> dict:
    """The state a callback saved in a Lightning checkpoint (``{}`` if none).

    Lightning keys ``checkpoint["callbacks"]`` by each callback's ``state_key``: the class name followed
    by a repr of the arguments that tell two instances apart (``ModelCheckpoint{'monitor': ..., ...}``).
    With several ``ModelCheckpoint`` callbacks (``configs/defaults.yaml`` has one for the best epoch and one
    for the last), ``monitored`` picks the one with a monitor (``True``), without (``False``) or the first.

    Args:
        checkpoint: a loaded checkpoint (``torch.load(path, weights_only=True)``).
        kind: the callback's class name, ``ModelCheckpoint`` or ``EarlyStopping``.
        monitored: see above; ignored for other kinds.
    """
    states = [(k, v) for k, v in (checkpoint.get("callbacks") or {}).items() if str(k).startswith(kind)]
    if kind == "ModelCheckpoint" and monitored is not None:
        states = [(k, v) for k, v in states if ("'monitor': None" not in str(k)) == monitored]
    return dict(states[0][1]) if states else {}


def is_user_config_error(err: BaseException) -> bool:
    """Whether an exception is a verdict on the user's config rather than a bug: jsonargparse's parse errors
    and Lightning's ``MisconfigurationException`` (a config that cannot run)."""
    from jsonargparse import ArgumentError
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    return isinstance(err, (ArgumentError, MisconfigurationException))


#: The ``LightningCLI`` method that reads ``--ckpt_path`` to take the model's hyperparameters from the
#: checkpoint (private; overridden by ``GraphMaticCLI`` to find and check the checkpoint first).
LIGHTNING_CLI_CKPT_HOOK = "_parse_ckpt_path"
