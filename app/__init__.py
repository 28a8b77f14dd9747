"""What users run: the CLI and its subcommands, sweeps, rerun recordings, output
files and signal handling, progress, and the benches. It may import every
layer; no library layer imports it."""
