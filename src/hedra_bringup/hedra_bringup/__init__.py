"""HEDRA bringup: launch files, parameter profiles, one-process runner, demo."""
