
Badapted.mlp.2.biasJÒv=œ=£Õ¼