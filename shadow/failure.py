"""A falsy failure value that carries its reason (as scikit-image's ``FailedEstimation``)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Failed"]


@dataclass(frozen=True)
class Failed:
    """Returned by an estimator that cannot produce a trustworthy result.

    It is falsy, so ``if not (est := fit(...)): raise ValueError(est.reason)`` reads well.
    """

    reason: str

    def __bool__(self) -> bool:
        return False

    def __str__(self) -> str:
        return self.reason
