"""python -m services.mapper: the offline commands (`cli.py`)."""

import sys

from services.mapper.cli import main

sys.exit(main())
