"""`python -m dronenav_mj` runs the CLI."""

from dronenav_mj.cli import main

raise SystemExit(main())
