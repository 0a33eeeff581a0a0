import sys

if __name__ == "__main__":
    if sys.argv[1:2] == ["check"]:
        sys.exit("the check command moved: python -m evaluation.obstacle_check DEPTH ...")
    from .main import main

    sys.exit(main())
