"""The simulation's float64 functions computed alike on every x86-64 CPU.

highway-env's kinematics, its IDM and MOBIL drivers and its lanes (and the exact fast
simulation after them) call numpy's float64 sin, cos, tan, arcsin, arctan, arctan2 and
power, one scalar at a time. On a CPU with AVX-512, numpy computes these with the loops it
builds on Intel's SVML, whose results differ from the C library's in their last bits; on
other x86-64 CPUs numpy calls the C library. A drive grows such a difference, and the same
seed then drives another episode: the route follower, which uses no network at all, reached
the goal on 9 of the 20 dense seeds of scripts/checkpoint_returns.py on the CPU with
AVX-512 that first ran it (data/checkpoint_returns.json as first written), and on 8 of
them on one without, with the same code and packages.

numpy picks its loops once, when it is imported, and leaves out those named in the
environment variable NPY_DISABLE_CPU_FEATURES. `import drlurban` before numpy sets it to
`AVX512_LOOPS` (unless it is set already), so that the process, and the processes it starts,
compute the simulation with the C library on every CPU: runs trained and scored on machines
of different kinds then drive the same episodes from the same actions, and a run's greedy
episodes in float64 (drlurban.agents.common.Agent.greedy) replay on any of them. Where numpy
was imported first, its AVX-512 loops stay on; `avx512_loops_active` tells.
"""

from __future__ import annotations

import os
import sys

#: numpy 2.4's names of its AVX-512 loop families (its `__cpu_dispatch__` on x86-64)
AVX512_LOOPS = "X86_V4 AVX512_ICL AVX512_SPR"
VARIABLE = "NPY_DISABLE_CPU_FEATURES"
#: What to do where numpy's AVX-512 loops are on, for a replay of a run scored without them.
REPLAY_ADVICE = (f"numpy computes the simulation's float64 functions with its AVX-512 loops in this process (it was "
                 f"imported before drlurban): start Python with {VARIABLE}='{AVX512_LOOPS}', or import drlurban before numpy")


def switch_off_avx512_loops() -> None:
    """Names numpy's AVX-512 loops in NPY_DISABLE_CPU_FEATURES for this process and its
    children, when numpy is not imported yet and the variable is not set."""
    if "numpy" not in sys.modules and VARIABLE not in os.environ:
        os.environ[VARIABLE] = AVX512_LOOPS


def avx512_loops_active() -> bool:
    """Whether numpy computes with AVX-512 loops in this process (a CPU with AVX-512, and
    numpy imported before drlurban or with another NPY_DISABLE_CPU_FEATURES)."""
    from numpy._core._multiarray_umath import __cpu_features__

    return any(__cpu_features__.get(name, False) for name in AVX512_LOOPS.split())

