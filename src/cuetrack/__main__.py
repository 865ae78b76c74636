from cuetrack.cli import main

raise SystemExit(main())
