import sys

from tamma_lerobot.experiments.cli import main

sys.exit(main())
