"""Where training and acting run: ``--device auto|cpu|cuda[:N]``, resolved once, and bf16 autocast.

``auto`` takes the first CUDA device when torch sees one, else the CPU. Batches are sampled on the
CPU (numpy) and moved once per update; policies take and return numpy on the CPU side. On CUDA the
random streams are CUDA's, so a seed gives the same curve per device, not across devices.
"""

from __future__ import annotations

import re
from typing import Any

DEVICE_CHOICES = ("auto", "cpu", "cuda")


def check_device_name(name: str) -> None:
    """Refuse a device name that is none of auto, cpu, cuda, cuda:N (whether it is usable here aside)."""
    if not re.fullmatch(r"auto|cpu|cuda(:[0-9]+)?", name or ""):
        raise ValueError(f"unknown device {name!r}; expected one of auto, cpu, cuda, cuda:N")


def resolve_device(name: str = "cpu"):
    """``auto``/``cpu``/``cuda``/``cuda:N`` -> a ``torch.device``; an unusable choice says why."""
    import torch

    check_device_name(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():  # cuda or cuda:N
        raise ValueError(f"--device {name}: torch sees no CUDA device (this torch build: {torch.__version__}); "
                         "use --device cpu or --device auto")
    index = int(name.split(":")[1]) if ":" in name else 0
    if index >= torch.cuda.device_count():
        raise ValueError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) are visible")
    return torch.device(name)


def place(algo: Any, device: str = "cpu"):
    """Resolve ``device`` and move ``algo`` there (a no-op on the CPU, where algorithms are built)."""
    target = resolve_device(device)
    if target.type != "cpu":
        algo.to(target)
    return target


def to_device(batch: Any, device) -> Any:
    """A batch (tensor, or dict/list/tuple of them) on ``device``; other values pass through."""
    import torch

    if isinstance(batch, torch.Tensor):
        return batch if batch.device == device else batch.to(device, non_blocking=True)
    if isinstance(batch, dict):
        return {k: to_device(v, device) for k, v in batch.items()}
    if isinstance(batch, (list, tuple)):
        return type(batch)(to_device(v, device) for v in batch)
    return batch


def move_tensors(owner: Any, device, optimizers: dict | None = None, modules=()) -> None:
    """Move ``modules`` and every module and tensor attribute of ``owner`` to ``device``, and point
    ``optimizers`` at the moved parameters (moves between CPU and CUDA keep each parameter object;
    others, such as to ``meta``, make new ones)."""
    import torch

    moved: dict[int, torch.nn.Parameter] = {}

    def move_module(module: torch.nn.Module) -> None:
        before = list(module.parameters())
        module.to(device)
        moved.update({id(old): new for old, new in zip(before, module.parameters(), strict=True)})

    for module in modules:
        move_module(module)
    for key, value in list(vars(owner).items()):
        if isinstance(value, torch.nn.Module):
            move_module(value)
        elif isinstance(value, torch.nn.Parameter):
            new = torch.nn.Parameter(value.detach().to(device), requires_grad=value.requires_grad)
            setattr(owner, key, new)
            moved[id(value)] = new
        elif isinstance(value, torch.Tensor):
            setattr(owner, key, value.to(device))
    for optimizer in (optimizers or {}).values():
        for group in optimizer.param_groups:
            group["params"] = [moved.get(id(p), p) for p in group["params"]]
