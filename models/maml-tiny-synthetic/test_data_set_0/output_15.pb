
Badapted.mlp.2.biasJã@Æ<·^Î<ñoÚ;