"""The application: the command line, the default comparison, benchmarks and the engine
conformance suite."""
