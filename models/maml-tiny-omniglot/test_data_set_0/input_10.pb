
Bparams.mlp.2.biasJÈÞ«=Ôþ‰=ã¤{»