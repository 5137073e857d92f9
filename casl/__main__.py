import sys

from casl.cli import main

sys.exit(main())
