from tagloc.cli import main

raise SystemExit(main())
