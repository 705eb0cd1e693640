import sys

from sparsewalk.cli import main

sys.exit(main())
