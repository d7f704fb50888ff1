"""A simulated reduction rig (soft tissue, bone contact, axis, force sensor)
that speaks the same interface as the hardware (:mod:`plant.interface`).

- :mod:`sim_plant.rig`: ``RigParams``, ``rig_initial_state`` / ``rig_step`` (pure), ``SimRig``
- :mod:`sim_plant.lti`: python-control models of tissue, contact and servo axis
- :mod:`sim_plant.experiments`: the paper's 19 experiments, their protocol, Fig. 12
- :mod:`sim_plant.scenarios`: named rigs for ``fracture-teleop sim-plant --scenario``

See ``docs/sim_plant.md`` for the models, every default's source and the calibration.
"""
