from twrctl.cli.main import app

app()
