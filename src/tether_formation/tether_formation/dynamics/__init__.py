"""The formation model, defined once with CasADi: equations, scaling, state maps, propagation."""
