import sys

from worldplan.cli import main

sys.exit(main())
