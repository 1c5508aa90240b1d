"""``python -m dlsm_plugin.cli`` (and ``python -m dlsm_plugin``): the ``dlsm`` command."""

import sys

from dlsm_plugin.cli import main

sys.exit(main())
