"""nashlab datamodules: PMP trajectories and collocation points, sampled on the device, resumable.

``build_datamodule(config)`` returns the datamodule of a config: :class:`~datamodules.game.GameDataModule`
for a differential game, :class:`~datamodules.toy.ToyDataModule` for the toy.
"""


def build_datamodule(config, game=None):
    from configs.experiment import TOY_GAME

    game = game if game is not None else config.game.build()
    if config.game.name == TOY_GAME:
        from datamodules.toy import ToyDataModule

        return ToyDataModule(config, game)
    from datamodules.game import GameDataModule

    return GameDataModule(config, game)
