import sys

from services.depth_capture.main import main

sys.exit(main())
