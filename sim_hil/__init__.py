"""Plant emulator: ARMA test plants, power-system models, scenarios, studies and the HIL rig."""
