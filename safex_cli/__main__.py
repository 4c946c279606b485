from safex_cli.cli import main

main()
