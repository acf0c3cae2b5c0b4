"""Every Hydra app of ustar: a config in, plain arguments to the library, files and a status out.

- `ustar.cli.train`: ``python train.py`` (validate, build, fit, test, evaluate);
- `ustar.cli.eval`: ``python eval.py`` (evaluate a run, or aggregate runs over seeds);
- `ustar.cli.generate`: ``python -m ustar.data.generate`` (the JSBSim dataset);
- `ustar.cli.verify`: ``python -m ustar.data.verify`` (check a dataset against its manifest);
- `ustar.cli.px4`: ``python -m ustar.data.px4`` (PX4 logs to a dataset).

Nothing below this package (physics, nn, metrics, data, models, lit) imports it.
"""
