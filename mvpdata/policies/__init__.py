"""The policies mvpdata trains and evaluates: what train, eval and export share about one."""
