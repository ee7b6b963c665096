"""Feature backends, one module per library; look them up through :mod:`detectors.registry`."""

__all__: list[str] = []
