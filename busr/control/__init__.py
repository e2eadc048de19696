"""The controller the C is generated from: frames, trigonometry, consensus (eq. 23), ADRC, PID,
thrust allocation and the step.  Every function here is traced into C (codegen/trace.py); it
imports only busr.numeric.backends."""
