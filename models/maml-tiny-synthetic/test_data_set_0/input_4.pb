
Binner_lrJc˜Ì=