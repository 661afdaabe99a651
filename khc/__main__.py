from khc.cli.main import main

if __name__ == "__main__":  # a spawned worker process re-imports this module
    raise SystemExit(main())
