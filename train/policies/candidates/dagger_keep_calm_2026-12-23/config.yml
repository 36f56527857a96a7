imitation: {'episodes': 110, 'seed': 0, 'epochs': 30, 'workers': 2, 'out': 'runs/dagger2', 'dagger_iterations': 2, 'generated_share': 0.35, 'keep_calm': True}
