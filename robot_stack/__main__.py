from robot_stack.cli import main

raise SystemExit(main())
