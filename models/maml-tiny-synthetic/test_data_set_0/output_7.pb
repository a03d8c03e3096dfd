
Bmeta.inner_lrJp¹Õ=