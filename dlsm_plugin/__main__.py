"""``python -m dlsm_plugin.cli``: the ``dlsm`` command."""

import sys

from dlsm_plugin.cli import main

sys.exit(main())
