"""A simulated reduction rig (soft tissue, bone contact, axis, force sensor)
that speaks the same interface as the hardware (:mod:`plant.interface`)."""
