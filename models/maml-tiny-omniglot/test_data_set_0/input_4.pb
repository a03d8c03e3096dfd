
Binner_lrJ!ò=