import sys

from services.motor_gateway.main import main

sys.exit(main())
