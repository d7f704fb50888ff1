"""The master side: force-feedback devices, force rendering and haptic cues."""
