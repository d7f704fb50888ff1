"""Training on the simulated rig: scored attempts on a case library, progress per trainee.

- :mod:`teleop.training.score`: the pure scorer (trace -> score, components, feedback);
- :mod:`teleop.training.attempt`: one attempt through the demo's three processes, and its trace;
- :mod:`teleop.training.store`: the SQLite training database (versioned schema);
- :mod:`teleop.training.progress`: the curriculum and the trainee's report.

The case library is :mod:`sim_plant.cases`; the command is ``fracture-teleop train``.
"""
