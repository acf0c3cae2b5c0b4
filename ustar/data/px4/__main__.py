"""``python -m ustar.data.px4 input=DIR_OR_FILES root=OUT``; the app is `ustar.cli.px4`."""

if __name__ == "__main__":
    from ustar.cli.px4 import main

    main()
