
Bmeta.inner_lrJc˜Ì=