"""Loop closing: Sim(3) between two keyframes from matched map points."""
