"""The built-in layers. Each module is a plugin, registered exactly like a third party's."""
