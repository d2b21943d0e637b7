"""plant.ledger: the run's counts, in the radio's words, and the messages made of them."""

from __future__ import annotations

import numpy as np

from diffmas.bus.messages import Command, Done
from diffmas.plant.ledger import Ledger
from diffmas.plant.radio import Radio
from diffmas.world.radio_channel import ChannelConfig

POS = np.array([[0.2, 0.2], [0.8, 0.2], [0.2, 0.8], [0.8, 0.8]])
SENSORS = np.array([[x, y] for x in (0.25, 0.75) for y in (0.25, 0.75)])


def _cmd(agent: int, tick: int, heard: int = 3, unavoidable: int = 0) -> Command:
    return Command(tick=tick, t=0.4, agent=agent, acceleration=(0.0, 0.0), spray=0.0, target=(0.5, 0.5),
                   cell_size=1, heard=heard, known=(), known_seq=(), samples=4, unavoidable=unavoidable)


def _ledger(diagnostics: bool = True) -> tuple[Ledger, Radio]:
    radio = Radio(ChannelConfig(seed=1), len(POS), 0.2)
    return Ledger(radio, SENSORS, 0.25, 3, diagnostics, keyed=False), radio


def test_a_tick_is_accounted_once_in_the_radios_words():
    ledger, radio = _ledger()
    air = radio.step(0, 0.4, POS, [0, 1, 2, 3])
    ledger.open_tick(0, 0.4, air, POS.copy(), (0, 1, 2, 3), readings=4)
    assert (ledger.tick_transmitted, ledger.tick_heard) == (4, 0)
    for i in (0, 1):
        ledger.answered(_cmd(i, 0))
        ledger.applied(_cmd(i, 0, unavoidable=1))
    assert ledger.tick_heard == 6 and ledger.take_unavoidable() == 2 and ledger.take_unavoidable() == 0
    rec = ledger.record
    diag = ledger.close(rec, [0, 1, 2, 3])
    assert diag is not None and (diag.tick, diag.transmitted, diag.offered, diag.delivered, diag.dropped) == (0, 4, 12, 12, 0)
    assert sum(diag.links.offered) == diag.offered and [a.agent for a in diag.agents] == [0, 1]
    assert ledger.close(rec, [0, 1, 2, 3]) is None  # accounted already
    tot = ledger.totals()
    assert (tot.transmitted, tot.offered, tot.delivered, tot.dropped) == (4, 12, 12, 0)
    assert tot.transmitted_by == {str(i): 1 for i in range(4)} and tot.delivered_to == {str(i): 3 for i in range(4)}
    assert tot.heard == {"0": 3, "1": 3} and tot.agent_ticks == 2
    assert (tot.samples_offered, tot.samples_delivered) == (4 * 4, 2 * 4)


def test_without_diagnostics_the_tick_is_accounted_and_no_message_made():
    ledger, radio = _ledger(diagnostics=False)
    ledger.open_tick(0, 0.4, radio.step(0, 0.4, POS, [0, 1, 2, 3]), POS.copy(), (0, 1, 2, 3), readings=4)
    ledger.answered(_cmd(2, 0))
    assert ledger.close(ledger.record, [0, 1, 2, 3]) is None
    assert ledger.comm.agent_ticks == 1 and ledger.comm.cell_error_count == 0


def test_done_carries_the_counts_once():
    ledger, radio = _ledger()
    ledger.open_tick(0, 0.4, radio.step(0, 0.4, POS, [0, 1, 2, 3]), POS.copy(), (0, 1, 2, 3), readings=4)
    ledger.drop(3, 0, 0.45, "lost liveliness")
    ledger.samples, ledger.late_ticks = 7, 1
    done = ledger.done(1.0, 3, rejected=2)
    assert isinstance(done, Done) and done.comm == ledger.totals()
    assert (done.dropped, done.dropped_t, done.dropped_why) == ({"3": 0}, {"3": 0.45}, {"3": "lost liveliness"})
    assert (done.samples, done.late_ticks, done.late_commands, done.rejected, done.ticks) == (7, 1, 0, 2, 3)
