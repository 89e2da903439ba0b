from twrctl.cli.main import main

main()
