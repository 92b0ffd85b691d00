"""The `twsbr` command line (Typer): one module per command; each parses, calls the packages below it
(`twsbr_gym.tuners`, `twsbr_gym.controllers`, `twsbr_gym`) and prints. `entry.py` is the console
script, `main.py` the app, `exiting.py` what happens on signals and closed streams."""
