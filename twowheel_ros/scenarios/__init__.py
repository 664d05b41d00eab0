"""The paper scenarios, reference signals, metrics, run logs and the headless runner."""
