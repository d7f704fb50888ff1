"""The master side: force-feedback devices, force rendering and haptic cues.

Public API (see docs/haptics.md):

- :mod:`haptics.device`: ``HapticDevice`` (Protocol), ``DeviceInput``,
  ``DeviceCapabilities``, ``PeriodicEffect``, ``Waveform``.
- :mod:`haptics.open`: ``open_device("sdl" | "evdev" | "virtual", config=..., clock=...)``.
- :mod:`haptics.master`: ``MasterHaptics(device, config).step(t_s, feedback, collision, status)``.
- :mod:`haptics.renderer`: pure ``step(state, RenderInputs, t_s, RendererConfig)``,
  ``Renderer``, ``RenderOutput``.
- :mod:`haptics.output`: ``render_to_device``, ``DeviceWriter``.
- :mod:`haptics.mapping`, :mod:`haptics.passivity`, :mod:`haptics.cues`: the parts.
- Backends: :mod:`haptics.sdl_device`, :mod:`haptics.evdev_device`,
  :mod:`haptics.virtual_operator` (imported on demand; SDL and evdev lazily).
- CLI: ``fracture-teleop haptics-probe`` (:mod:`haptics.cli_probe`).
"""
