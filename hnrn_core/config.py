"""Physical parameters shared by every backend and every policy (cheap to import)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class LidarConfig:
    """A TurtleBot3 LDS-like 2D laser."""

    n_beams: int = 360
    """Beams over 360 degrees; beam 0 points straight ahead, then counter-clockwise."""
    range_min_m: float = 0.12
    """Hits nearer than this read this."""
    range_max_m: float = 3.5
    """Beams that see nothing read this."""


@dataclass(frozen=True)
class WorldConfig:
    """The robots and the control loop."""

    dt_s: float = 0.1
    """Control period (Table 1: 0.1 s)."""
    v_max_mps: float = 1.0
    """Forward speed limit; commands are clipped to [-v_max, v_max]."""
    w_max_rps: float = 1.0
    """Turn rate limit; commands are clipped to [-w_max, w_max]."""
    goal_tolerance_m: float = 0.3
    """A robot this close to its target has arrived (the released platform's threshold)."""
    lidar: LidarConfig = field(default_factory=LidarConfig)
