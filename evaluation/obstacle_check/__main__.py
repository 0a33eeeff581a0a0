import sys

from evaluation.obstacle_check.check import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
