"""The paper's baseline experiment: the grid, the runner, the results store, the report."""
