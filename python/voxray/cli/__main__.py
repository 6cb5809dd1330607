"""``python -m voxray.cli``."""

from voxray.cli import main

raise SystemExit(main())
