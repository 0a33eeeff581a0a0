import sys

if __name__ == "__main__":
    if sys.argv[1:2] == ["check"]:  # what the watch sees in one depth frame
        from .check import main as check

        sys.exit(check(sys.argv[2:]))
    from .main import main

    sys.exit(main())
