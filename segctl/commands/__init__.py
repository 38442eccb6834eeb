"""One module per subcommand: `run_<command>(config, run) -> summary`, glue between the
science modules and the run store."""
