import sys

from monoobs.cli import main

sys.exit(main())
