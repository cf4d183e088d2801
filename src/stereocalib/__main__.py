import sys

from stereocalib.cli import main

sys.exit(main())
