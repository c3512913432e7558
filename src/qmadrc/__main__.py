import sys

from .app._program import main

sys.exit(main())
