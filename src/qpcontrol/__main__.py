"""``python -m qpcontrol``: the same command as ``qpcontrol``."""

from .cli import main

raise SystemExit(main())
