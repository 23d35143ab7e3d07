from bmpc.cli.main import main

main()
