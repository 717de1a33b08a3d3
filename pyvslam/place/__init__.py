"""Place recognition: a bag-of-binary-words vocabulary and a keyframe database."""
