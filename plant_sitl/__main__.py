import sys

from plant_sitl.cli import main

sys.exit(main())
