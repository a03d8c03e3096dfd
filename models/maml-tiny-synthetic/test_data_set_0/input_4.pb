
Binner_lrJp¹Õ=