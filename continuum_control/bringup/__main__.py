"""``python -m continuum_control.bringup``: runs :func:`continuum_control.bringup.cli.main`
(the console script ``bringup`` is ``continuum_control.bringup:main``, the same function)."""
import sys

from continuum_control.bringup.cli import main

sys.exit(main())
