import sys

from fc.cli import main

sys.exit(main())
