"""``python -m swarm_bridge`` runs the command line."""

import sys

from swarm_bridge.cli import main

sys.exit(main())
