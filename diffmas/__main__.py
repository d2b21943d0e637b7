from diffmas.cli.main import run

run()
