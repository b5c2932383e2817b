"""`python -m dronenav_mj` runs the CLI."""

try:
    from dronenav_mj.cli import main
except KeyboardInterrupt:  # Ctrl-C while the package imports: nothing has started
    raise SystemExit(130) from None

raise SystemExit(main())
