
Badapted.mlp.2.biasJ¦ª<~ÄÐ<@Î;