"""The treatment room: beam frame, camera stations, control frame, chair and patient head."""
