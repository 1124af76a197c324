"""Check actor weights before an agent swaps them in: hash, version, layout, finite values.

The learner publishes `(params, version, sha256)`, `sha256 = params_sha256(params)`, the digest
of the canonical bytes below (independent of how the message packs them). An agent accepts an
update only if the digest matches (no corruption, truncation or mixed-up arrays), the version is
newer than the one it runs (no replay of old weights; a learner restarted from its checkpoint
keeps counting up), every array has the name, dtype and shape of the actor it already runs (a
wrong network would crash inference or silently misbehave) and every value is finite. Anything
else is rejected, counted by reason, and the agent keeps driving with the weights it has.
Who may publish weights at all is the router ACL's job (`deploy/security/acl.py`).
"""

from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass, field

import numpy as np


def params_sha256(params: dict[str, np.ndarray]) -> str:
    """sha256 over, for each array in name order: name, dtype, shape, then its C-order bytes."""
    h = hashlib.sha256()
    for name in sorted(params):
        a = np.ascontiguousarray(params[name])
        h.update(f"{name}\0{a.dtype.str}\0{','.join(map(str, a.shape))}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


class WeightsRejected(ValueError):
    """An actor update that must not be applied; `reason` is one short word for counting."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"actor weights rejected ({reason}): {detail}")
        self.reason = reason


def check_weights(params: dict[str, np.ndarray], version: int, sha256: str,
                  reference: dict[str, np.ndarray] | None, current_version: int | None) -> None:
    """Raise WeightsRejected unless the update may be swapped in (see the module docstring)."""
    if not isinstance(version, (int, np.integer)) or isinstance(version, bool) or version < 0:
        raise WeightsRejected("version", f"version must be a non-negative integer, got {version!r}")
    if current_version is not None and version <= current_version:
        raise WeightsRejected("stale", f"version {version} is not newer than the running {current_version}")
    if not isinstance(params, dict) or not params:
        raise WeightsRejected("layout", "no arrays")
    if reference is not None:
        if sorted(params) != sorted(reference):
            raise WeightsRejected("layout", f"arrays {sorted(params)} differ from the actor's {sorted(reference)}")
        for name, ref in reference.items():
            a = params[name]
            if not isinstance(a, np.ndarray) or a.shape != ref.shape or a.dtype != ref.dtype:
                got = (getattr(a, "dtype", type(a).__name__), getattr(a, "shape", None))
                raise WeightsRejected("layout", f"{name} is {got}, the actor needs ({ref.dtype}, {ref.shape})")
    digest = params_sha256(params)
    if not isinstance(sha256, str) or digest != sha256.lower():
        raise WeightsRejected("hash", f"sha256 {str(sha256)[:16]}... does not match the arrays ({digest[:16]}...)")
    for name, a in params.items():
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise WeightsRejected("nonfinite", f"{name} contains NaN or infinite values")


@dataclass
class WeightsGate:
    """The agent's door for weight updates: remembers the running version, counts rejections."""

    reference: dict[str, np.ndarray] | None = None
    """Arrays of the actor currently running (layout to match); None until the first accepted update."""
    version: int | None = None
    rejected: Counter = field(default_factory=Counter)
    accepted: int = 0

    def offer(self, params: dict[str, np.ndarray], version: int, sha256: str) -> str | None:
        """None when accepted (the caller swaps the weights in), else the rejection message."""
        try:
            check_weights(params, version, sha256, self.reference, self.version)
        except WeightsRejected as exc:
            self.rejected[exc.reason] += 1
            return str(exc)
        self.reference = {k: v for k, v in params.items()}
        self.version = int(version)
        self.accepted += 1
        return None
