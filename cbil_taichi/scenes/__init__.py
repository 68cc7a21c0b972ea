"""Built-in reference scenes (TOML): see cbil_taichi.video.reference."""
