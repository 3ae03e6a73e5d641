"""Capture: videos (plan, captions, encode, video), the Record folder, stills and filmstrips, replays, headless recording."""
