"""Numbers the C is made of: the numeric backends (f64, f32, fixed point), their batch form over
numpy arrays, the recording of ops, the C struct model and the paper's constants.  Imports nothing
else of busr."""
