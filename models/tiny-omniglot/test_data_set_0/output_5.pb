
BactionsJ$áT?_Ô>uÒÉ=—?:í¯>6PE=C>?¥™>jbA=