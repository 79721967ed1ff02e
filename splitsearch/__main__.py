import sys

from splitsearch.cli import main

sys.exit(main())
