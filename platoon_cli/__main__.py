"""``python -m platoon_cli ...``: the ``platoon`` command."""

import sys

from platoon_cli.main import main

sys.exit(main())
