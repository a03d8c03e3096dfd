
Bmeta.mlp.2.biasJÈÞ«=Ôþ‰=ã¤{»