from khc.cli.main import main

raise SystemExit(main())
