try:
    from .cli import main
except KeyboardInterrupt:  # Ctrl-C while Python starts
    import sys

    print("domega: interrupted", file=sys.stderr)
    raise SystemExit(130) from None

raise SystemExit(main())
