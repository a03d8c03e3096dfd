
Bparams.mlp.2.biasJ¦Pö:êiô:Â	;