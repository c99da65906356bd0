"""Running trials: one trial to a result row, its cache, isolated worker processes, batches."""
