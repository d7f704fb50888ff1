"""Cost of one master render step (the 1 kHz loop's budget is 1000 us).

Run: ``python benchmarks/haptics.py [--steps N]``. Prints per-step cost
percentiles of the pure renderer, the virtual operator, the full
read-render-display step with the virtual operator, and an SDL virtual
joystick read (headless).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import time
from collections.abc import Callable

# This script is named like the package it measures: keep its own folder off
# the import path so that ``haptics`` is the package, not this file.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402

from haptics.device import DeviceInput  # noqa: E402
from haptics.master import MasterHaptics  # noqa: E402
from haptics.renderer import Renderer, RendererConfig  # noqa: E402
from haptics.virtual_operator import VirtualOperatorConfig, VirtualOperatorDevice  # noqa: E402
from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState  # noqa: E402


def measure(name: str, fn: Callable[[int], object], steps: int) -> None:
    cost = np.empty(steps)
    for i in range(steps):
        t0 = time.perf_counter_ns()
        fn(i)
        cost[i] = (time.perf_counter_ns() - t0) / 1000.0
    p50, p99, p999 = np.percentile(cost, [50, 99, 99.9])
    print(f"{name:<44} p50 {p50:7.1f} us   p99 {p99:7.1f} us   p99.9 {p999:7.1f} us   max {cost.max():7.1f} us")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    steps = parser.parse_args().steps

    def feedback(i: int) -> Feedback | None:
        state = SafetyState.COLLISION_CLAMPED if (i // 3000) % 2 else SafetyState.FOLLOWING
        return Feedback(i * 1e-3, i, -5.0 + np.sin(i * 1e-3), 0.0, 0.0, 1.0, state) if i % 10 == 0 else None

    r = Renderer(RendererConfig())
    reading = DeviceInput(0.0, (0.0, -0.4), (True, False))
    measure("renderer.step (pure)", lambda i: r.step(reading, i * 1e-3, feedback=feedback(i)), steps)

    t = [0.0]
    op = VirtualOperatorDevice(VirtualOperatorConfig(profile="tremor"), clock=lambda: t[0])

    def op_step(i: int) -> None:
        t[0] = i * 1e-3
        op.read()

    measure("virtual operator read (1 ms RK4 step)", op_step, steps)

    t2 = [0.0]
    master = MasterHaptics(VirtualOperatorDevice(VirtualOperatorConfig(), clock=lambda: t2[0]))

    def full(i: int) -> None:
        t2[0] = i * 1e-3
        ev = CollisionEvent(t2[0], i, 2.0, -5.0, 0.0) if i % 3000 == 1500 else None
        master.step(t2[0], feedback=feedback(i), collision=ev)

    measure("MasterHaptics.step (virtual device)", full, steps)

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    try:
        from haptics.sdl_device import SdlConfig, SdlDevice, load_sdl

        sdl2 = load_sdl()
    except Exception as exc:  # noqa: BLE001 - optional part of the benchmark
        print(f"SDL read: skipped ({exc})")
        return
    sdl2.SDL_InitSubSystem(sdl2.SDL_INIT_JOYSTICK)
    desc = sdl2.SDL_VirtualJoystickDesc()
    desc.version = sdl2.SDL_VIRTUAL_JOYSTICK_DESC_VERSION
    desc.type = sdl2.SDL_JOYSTICK_TYPE_UNKNOWN
    desc.naxes, desc.nbuttons, desc.name = 2, 4, b"bench stick"
    index = sdl2.SDL_JoystickAttachVirtualEx(ctypes.byref(desc))
    dev = SdlDevice(SdlConfig(joystick=index))
    measure("SdlDevice.read (virtual joystick)", lambda i: dev.read(), steps)
    dev.close()
    sdl2.SDL_JoystickDetachVirtual(index)
    sdl2.SDL_QuitSubSystem(sdl2.SDL_INIT_JOYSTICK)


if __name__ == "__main__":
    main()
