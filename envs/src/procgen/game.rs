//! The 16 Procgen games and the distribution modes each one accepts. libenv kills the
//! process on an unknown name or an unsupported mode, so both are checked here first.

use std::fmt;
use std::str::FromStr;

use super::ProcgenError;

/// One of the 16 Procgen games (procgen 0.10.7 `ENV_NAMES`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Game {
    Bigfish,
    Bossfight,
    Caveflyer,
    Chaser,
    Climber,
    Coinrun,
    Dodgeball,
    Fruitbot,
    Heist,
    Jumper,
    Leaper,
    Maze,
    Miner,
    Ninja,
    Plunder,
    Starpilot,
}

impl Game {
    pub const ALL: [Game; 16] = [
        Game::Bigfish,
        Game::Bossfight,
        Game::Caveflyer,
        Game::Chaser,
        Game::Climber,
        Game::Coinrun,
        Game::Dodgeball,
        Game::Fruitbot,
        Game::Heist,
        Game::Jumper,
        Game::Leaper,
        Game::Maze,
        Game::Miner,
        Game::Ninja,
        Game::Plunder,
        Game::Starpilot,
    ];

    /// The name libenv's game registry knows it by.
    pub fn name(self) -> &'static str {
        match self {
            Game::Bigfish => "bigfish",
            Game::Bossfight => "bossfight",
            Game::Caveflyer => "caveflyer",
            Game::Chaser => "chaser",
            Game::Climber => "climber",
            Game::Coinrun => "coinrun",
            Game::Dodgeball => "dodgeball",
            Game::Fruitbot => "fruitbot",
            Game::Heist => "heist",
            Game::Jumper => "jumper",
            Game::Leaper => "leaper",
            Game::Maze => "maze",
            Game::Miner => "miner",
            Game::Ninja => "ninja",
            Game::Plunder => "plunder",
            Game::Starpilot => "starpilot",
        }
    }

    /// Whether libenv accepts `mode` for this game (`Game::parse_options` in game.cpp: easy and
    /// hard everywhere, extreme and memory only for a few games).
    pub fn supports(self, mode: DistributionMode) -> bool {
        match mode {
            DistributionMode::Easy | DistributionMode::Hard => true,
            DistributionMode::Extreme => matches!(
                self,
                Game::Chaser | Game::Dodgeball | Game::Leaper | Game::Starpilot
            ),
            DistributionMode::Memory => matches!(
                self,
                Game::Caveflyer
                    | Game::Dodgeball
                    | Game::Heist
                    | Game::Jumper
                    | Game::Maze
                    | Game::Miner
            ),
        }
    }

    /// The modes this game accepts, for error messages.
    pub fn supported_modes(self) -> Vec<DistributionMode> {
        DistributionMode::ALL
            .into_iter()
            .filter(|mode| self.supports(*mode))
            .collect()
    }

    /// Parses a task id `procgen:<game>`.
    pub fn from_task_id(task: &str) -> Result<Game, ProcgenError> {
        match task.strip_prefix("procgen:") {
            Some(name) => name.parse(),
            None => Err(ProcgenError::NotAProcgenTask(task.to_owned())),
        }
    }
}

impl FromStr for Game {
    type Err = ProcgenError;

    fn from_str(name: &str) -> Result<Game, ProcgenError> {
        Game::ALL
            .into_iter()
            .find(|game| game.name() == name)
            .ok_or_else(|| ProcgenError::UnknownGame(name.to_owned()))
    }
}

impl fmt::Display for Game {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Procgen's level distribution (`DistributionMode` in game.h). Python's `exploration` is
/// not a libenv mode (it is hard mode on one fixed level), so it is not offered here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DistributionMode {
    Easy,
    Hard,
    Extreme,
    Memory,
}

impl DistributionMode {
    pub const ALL: [DistributionMode; 4] = [
        DistributionMode::Easy,
        DistributionMode::Hard,
        DistributionMode::Extreme,
        DistributionMode::Memory,
    ];

    /// The int32 libenv's `distribution_mode` option expects.
    pub fn libenv_value(self) -> i32 {
        match self {
            DistributionMode::Easy => 0,
            DistributionMode::Hard => 1,
            DistributionMode::Extreme => 2,
            DistributionMode::Memory => 10,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DistributionMode::Easy => "easy",
            DistributionMode::Hard => "hard",
            DistributionMode::Extreme => "extreme",
            DistributionMode::Memory => "memory",
        }
    }
}

impl FromStr for DistributionMode {
    type Err = ProcgenError;

    fn from_str(name: &str) -> Result<DistributionMode, ProcgenError> {
        DistributionMode::ALL
            .into_iter()
            .find(|mode| mode.name() == name)
            .ok_or_else(|| ProcgenError::UnknownDistributionMode(name.to_owned()))
    }
}

impl fmt::Display for DistributionMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_game_round_trips_through_its_name() {
        for game in Game::ALL {
            assert_eq!(game.name().parse::<Game>().unwrap(), game);
            assert_eq!(
                Game::from_task_id(&format!("procgen:{game}")).unwrap(),
                game
            );
        }
    }

    #[test]
    fn unknown_names_and_tasks_are_typed_errors() {
        assert!(matches!(
            "coinrun_old".parse::<Game>(),
            Err(ProcgenError::UnknownGame(_))
        ));
        assert!(matches!(
            "Ninja".parse::<Game>(),
            Err(ProcgenError::UnknownGame(_))
        ));
        assert!(matches!(
            Game::from_task_id("minigrid:ninja"),
            Err(ProcgenError::NotAProcgenTask(_))
        ));
        assert!(matches!(
            "exploration".parse::<DistributionMode>(),
            Err(ProcgenError::UnknownDistributionMode(_))
        ));
    }

    #[test]
    fn mode_support_follows_game_cpp() {
        assert_eq!(
            Game::Ninja.supported_modes(),
            [DistributionMode::Easy, DistributionMode::Hard]
        );
        assert_eq!(Game::Dodgeball.supported_modes(), DistributionMode::ALL);
        assert!(Game::Starpilot.supports(DistributionMode::Extreme));
        assert!(!Game::Starpilot.supports(DistributionMode::Memory));
        assert!(Game::Maze.supports(DistributionMode::Memory));
    }
}
