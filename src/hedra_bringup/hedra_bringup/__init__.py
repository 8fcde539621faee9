"""HEDRA bringup: launch files, bringup configs, one-process runner, demo."""
