"""Type stub of the compiled RincfFast step (_rincf_kernel.c)."""

from collections.abc import Sequence
from typing import Any

S_LEN: int
P_LEN: int
RUN_HGAIN: int

def step(
    S: Any,
    P: Any,
    dt: float,
    g: Sequence[float],
    a: Sequence[float],
    m: Sequence[float] | None,
    compensated: bool,
) -> int: ...
def run(
    S: Any,
    P: Any,
    t: Any,
    g: Any,
    a: Any,
    m: Any | None,
    max_dt: float,
    t_prev: float,
    q_out: Any,
    b_out: Any,
    flags_out: Any,
    hgain_out: Any | None = None,
) -> tuple[int, float]: ...

COV_LEN: int

def cov_propagate(
    P_in: Any,
    consts: Any,
    P_out: Any,
    dt: float,
    s: float,
    gamma: float,
    heading_gain: float,
    wx: float,
    wy: float,
    wz: float,
    lowpass: bool,
    mag_used: bool,
    new: bool,
) -> None: ...
