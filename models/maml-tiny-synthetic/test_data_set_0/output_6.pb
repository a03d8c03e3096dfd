
Bmeta.mlp.2.biasJð'Û<IRé<¨¶”<