
Bparams.mlp.2.biasJð'Û<IRé<¨¶”<