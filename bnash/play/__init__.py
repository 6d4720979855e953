"""``bnash play``: people play with an agent in the browser, and every game becomes human data.

Reading order: ``game`` (one live game: the tick, the agent's plan, the frame, what the agent
thinks), ``recording`` (the journal written as the game goes, the play split, the 2019 columns),
``workers`` (the processes the agents plan in and finished games are recorded by), ``host`` (the
games of a server: one timer per game, the workers, recording; ``bnash study run`` serves its games
through it too), ``access`` (who may connect), ``server`` (the aiohttp app: the page, websockets),
``command`` (``bnash play``), and for benchmarks and tests ``client`` (a policy playing through the
server) and ``scripted`` (a quirky scripted cook standing in for a person). The page is
``static/``: ``game.js`` draws a game and sends its keys, ``play.js`` is the play page.
"""
