
Bmeta.inner_lrJ!ò=