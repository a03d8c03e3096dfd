
Bmeta.mlp.2.biasJ¦Pö:êiô:Â	;