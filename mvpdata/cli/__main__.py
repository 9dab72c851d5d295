from mvpdata.cli import main

main()
