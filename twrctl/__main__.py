from twrctl.cli.entry import main

main()
