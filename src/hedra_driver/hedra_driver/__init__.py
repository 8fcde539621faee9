"""HEDRA driver: wire protocol, length-counts mapping, driver node, mock board."""
