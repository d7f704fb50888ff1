"""``python -m teleop`` is the same as the ``fracture-teleop`` command."""

from teleop.cli import main

raise SystemExit(main())
