"""The runtime: generated code behind one backend API, the numpy plant, scenarios, the
closed-loop driver, control laws and run folders. It never imports a symbolic engine."""
